//! Checks that cannot run on this machine say so twice: on stderr, where `cargo test`
//! shows it with `--nocapture`, and as a line appended to the file named by
//! `OPAC_SKIP_LOG`, which `make test` reads back at its end so that a green run cannot
//! hide a skipped check (scripts/skip-line.sh).

use std::io::Write;

/// Records that `check` did not run, and why.
pub fn skipped(check: &str, why: &str) {
    eprintln!("SKIP {check}: {why}");
    let Some(path) = std::env::var_os("OPAC_SKIP_LOG") else {
        return;
    };
    // Appends of one short line each do not interleave between test processes.
    let line = format!("{check}: {}\n", why.replace('\n', " "));
    if let Err(e) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| f.write_all(line.as_bytes()))
    {
        panic!("cannot record a skip in {}: {e}", path.to_string_lossy());
    }
}
