//! Memory a configuration needs, checked against the machine's before anything large is
//! allocated, so that a configuration too big for the machine is refused with both
//! numbers instead of aborting in the allocator.
//!
//! Estimates are in bytes, computed in saturating `u64` arithmetic so that no input
//! overflows them (a saturated estimate is simply refused). The machine's memory is the
//! smaller of `/proc/meminfo`'s `MemTotal` and the control group's limit (cgroup v2
//! `memory.max` or v1 `memory.limit_in_bytes`), which is what a Slurm job gets.

use std::path::Path;

/// A configuration refused because it needs more memory than the machine has.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{what} needs about {} of memory, but this machine has {}; make it smaller",
    human_bytes(*need),
    human_bytes(*have)
)]
pub struct TooLarge {
    /// What needs the memory, e.g. "the replay buffer (1000000 transitions)".
    pub what: String,
    /// The estimate, in bytes.
    pub need: u64,
    /// The machine's memory, in bytes.
    pub have: u64,
}

/// `a * b` in bytes, saturating.
pub fn mul(a: u64, b: u64) -> u64 {
    a.saturating_mul(b)
}

/// The sum of `parts`, saturating.
pub fn sum(parts: impl IntoIterator<Item = u64>) -> u64 {
    parts.into_iter().fold(0, u64::saturating_add)
}

/// `bytes` as a person reads it: `512 B`, `3.2 MiB`, `2.8 GiB`, `3.6e4 PiB`.
pub fn human_bytes(bytes: u64) -> String {
    const UNITS: [&str; 6] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = bytes as f64;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    match unit {
        0 => format!("{bytes} B"),
        _ if v >= 1e4 => format!("{v:.1e} {}", UNITS[unit]),
        _ => format!("{v:.1} {}", UNITS[unit]),
    }
}

/// The first number of a `key:` line of `/proc/meminfo`-shaped text, in bytes.
fn meminfo_bytes(text: &str, key: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(key))?;
    let kib: u64 = line[key.len()..]
        .trim_start_matches(':')
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    Some(kib.saturating_mul(1024))
}

/// A cgroup limit file's value: `None` for `max`, a missing file, or a v1 "no limit"
/// (a value near `i64::MAX`).
fn cgroup_limit(path: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let v: u64 = text.trim().parse().ok()?;
    (v < 1 << 60).then_some(v)
}

/// The memory this process may use: the smaller of the machine's total and its control
/// group's limit. `None` where neither can be read (not Linux).
pub fn machine_memory() -> Option<u64> {
    let total = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| meminfo_bytes(&t, "MemTotal"));
    let group = [
        "/sys/fs/cgroup/memory.max",
        "/sys/fs/cgroup/memory/memory.limit_in_bytes",
    ]
    .iter()
    .find_map(|p| cgroup_limit(Path::new(p)));
    match (total, group) {
        (Some(t), Some(g)) => Some(t.min(g)),
        (t, g) => t.or(g),
    }
}

/// Refuses `need` bytes for `what` when they exceed `have`.
pub fn check_against(what: &str, need: u64, have: u64) -> Result<(), TooLarge> {
    if need > have {
        return Err(TooLarge {
            what: what.to_string(),
            need,
            have,
        });
    }
    Ok(())
}

/// Refuses `need` bytes for `what` when they exceed [`machine_memory`]; lets everything
/// through where the machine's memory is unknown.
pub fn check(what: &str, need: u64) -> Result<(), TooLarge> {
    match machine_memory() {
        Some(have) => check_against(what, need, have),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meminfo_is_read_in_kib() {
        let text = "MemTotal:       24576000 kB\nMemFree:  1 kB\n";
        assert_eq!(meminfo_bytes(text, "MemTotal"), Some(24_576_000 * 1024));
        assert_eq!(meminfo_bytes(text, "Missing"), None);
        assert_eq!(meminfo_bytes("MemTotal: lots kB", "MemTotal"), None);
    }

    #[test]
    fn this_machine_has_memory() {
        let m = machine_memory().expect("Linux has /proc/meminfo");
        assert!(m > 1 << 26, "{m} bytes");
    }

    #[test]
    fn refusal_names_both_numbers() {
        let e = check_against("the replay buffer", 3 << 30, 1 << 30).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("3.0 GiB") && msg.contains("1.0 GiB"), "{msg}");
        assert!(check_against("x", 1 << 30, 1 << 30).is_ok());
    }

    #[test]
    fn arithmetic_saturates() {
        assert_eq!(mul(u64::MAX / 2, 3), u64::MAX);
        assert_eq!(sum([u64::MAX, 1]), u64::MAX);
        assert_eq!(human_bytes(512), "512 B");
        assert_eq!(human_bytes(40_000_000_000_000_000), "35.5 PiB");
        assert_eq!(human_bytes(u64::MAX), "1.6e4 PiB");
    }
}
