//! The published package: what `cargo package` puts in it, and how large it may grow.
//!
//! The package holds the library, the binary, the assets the code loads (the plot font
//! and its licence), the examples, the benches, the derivations in `theory/`, the README
//! and both licences; the tests, their fixtures and the committed results stay in the
//! repository. The Rust crate registry caps a package at 10 MiB; ours is bounded well
//! below that, so that a fixture or result that slips into `include` fails here.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The largest `.crate` file accepted, in bytes (2 MiB).
const MAX_CRATE_BYTES: u64 = 2 * 1024 * 1024;

fn manifest_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn cargo() -> Command {
    let mut cmd = Command::new(env!("CARGO"));
    cmd.current_dir(manifest_dir());
    cmd
}

fn packaged_files() -> Vec<String> {
    let out = cargo()
        .args(["package", "--list", "--allow-dirty", "--offline"])
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo package --list failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("paths are UTF-8")
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn the_package_holds_the_library_and_what_it_loads_and_no_tests_or_results() {
    let files = packaged_files();
    for needed in [
        "Cargo.toml",
        "README.md",
        "LICENSE-MIT",
        "LICENSE-APACHE",
        "build.rs",
        "src/lib.rs",
        "src/main.rs",
        "assets/DejaVuSans.ttf",
        "assets/DejaVuSans.LICENSE",
        "examples/train_opac.rs",
        "examples/custom_task/main.rs",
        "examples/custom_task/pendulum.rs",
        "benches/tabular.rs",
        "theory/errata.md",
    ] {
        assert!(
            files.iter().any(|f| f == needed),
            "{needed} is not in the package"
        );
    }
    for left_out in [
        "tests/", "results/", "scripts/", "vendor/", "runs/", "target/",
    ] {
        let found: Vec<_> = files.iter().filter(|f| f.starts_with(left_out)).collect();
        assert!(found.is_empty(), "the package holds {left_out}: {found:?}");
    }
    // Every file the code includes at compile time is in the package.
    for src in files.iter().filter(|f| f.ends_with(".rs")) {
        let text = std::fs::read_to_string(manifest_dir().join(src)).unwrap();
        for (i, _) in text.match_indices("include_bytes!(\"") {
            let rel = &text[i + 16..];
            let rel = &rel[..rel.find('"').unwrap()];
            let target = normalise(&Path::new(src).parent().unwrap().join(rel));
            assert!(
                files.iter().any(|f| Path::new(f) == target),
                "{src} includes {rel} ({}), which the package leaves out",
                target.display()
            );
        }
    }
}

/// `a/b/../c` as `a/c`.
fn normalise(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for part in path.components() {
        match part {
            std::path::Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

#[test]
fn the_crate_file_stays_under_its_bound() {
    let target = std::env::temp_dir().join(format!("opac-package-{}", std::process::id()));
    let out = cargo()
        .args(["package", "--no-verify", "--allow-dirty", "--offline"])
        .arg("--target-dir")
        .arg(&target)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo package failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let name = format!("opac-{}.crate", env!("CARGO_PKG_VERSION"));
    let bytes = std::fs::metadata(target.join("package").join(&name))
        .expect("cargo package wrote the .crate")
        .len();
    std::fs::remove_dir_all(&target).unwrap();
    assert!(
        bytes <= MAX_CRATE_BYTES,
        "{name} is {bytes} bytes, above the bound of {MAX_CRATE_BYTES}"
    );
    // A package this small cannot hold the font, the one large asset the code loads.
    assert!(bytes > 200 * 1024, "{name} is only {bytes} bytes");
}
