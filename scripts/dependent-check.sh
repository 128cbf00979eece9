#!/usr/bin/env bash
# A crate outside this repository that depends on `opac` with the default features, as
# a user's crate would: by path on the packed .crate unpacked (what the Rust crate
# registry would serve, so this is also the build of the package that `cargo publish`
# would verify). It is told where libmujoco is only through MUJOCO_DYNAMIC_LINK_DIR (at
# build time, with an rpath from its own build script) and where the task models are only
# through OPAC_ASSETS_DIR, and its test runs Hopper-v5 rollouts through the library.
#
#   scripts/dependent-check.sh
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cargo=${CARGO:-cargo}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT

# A target folder of its own: nothing of the repository's builds is shared (another
# package source, another profile), and `make test` runs this beside them.
target=$root/target/dependent

version=$(sed -n 's/^version = "\(.*\)"/\1/p' "$root/Cargo.toml" | head -1)
(cd "$root" && "$cargo" package --no-verify --allow-dirty --quiet --target-dir "$target")
tar -xzf "$target/package/opac-$version.crate" -C "$scratch"

mkdir -p "$scratch/user/tests"
cat > "$scratch/user/Cargo.toml" <<TOML
[package]
name = "opac-dependent-check"
version = "0.0.0"
edition = "2021"
publish = false

[dependencies]
opac = { path = "$scratch/opac-$version" }

[workspace]

# What is checked is that it builds, links and runs; debug info would only slow it.
[profile.dev]
debug = false
TOML
# The dependency's versions as this repository resolved them.
cp "$root/Cargo.lock" "$scratch/user/Cargo.lock"
cat > "$scratch/user/build.rs" <<'RS'
// Where the program finds libmujoco at run time: the folder it was linked from.
fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
RS
cat > "$scratch/user/tests/rollout.rs" <<'RS'
//! Hopper-v5 through `opac` as a dependency: a seeded rollout runs to its end with
//! finite observations and rewards, and a second one with the same seed and actions
//! repeats it exactly; the run folders it would write name the commit it came from.

fn rollout(seed: u64) -> (Vec<f64>, usize, f64) {
    let mut env = opac::envs::make("Hopper-v5").expect("Hopper-v5 is a task");
    let spec = env.spec().clone();
    let mut obs = vec![0.0; spec.obs_dim];
    env.reset(Some(seed), &mut obs);
    let mut ret = 0.0;
    for t in 0..spec.max_episode_steps {
        let action: Vec<f64> = (0..spec.act_dim)
            .map(|i| 0.5 * ((7 * t + 3 * i) as f64).sin())
            .collect();
        let step = env.step(&action, &mut obs).expect("a valid action");
        assert!(obs.iter().all(|x| x.is_finite()) && step.reward.is_finite());
        ret += step.reward;
        if step.terminated || step.truncated {
            return (obs, t + 1, ret);
        }
    }
    panic!("the episode outlived its time limit");
}

#[test]
fn a_hopper_rollout_runs_through_the_dependency_and_repeats() {
    let (obs, steps, ret) = rollout(3);
    assert_eq!(obs.len(), 11);
    assert!(steps > 1, "{steps} steps");
    assert_eq!(rollout(3), (obs, steps, ret));
}

#[test]
fn the_packed_crate_knows_the_commit_it_was_packed_from() {
    let commit = opac::run_folder::BUILD_COMMIT;
    assert!(commit.len() >= 12 && commit != "unknown", "{commit}");
}
RS

echo "dependent-check: a scratch crate in $scratch/user depends on the packed opac $version"
cd "$scratch/user"
MUJOCO_DYNAMIC_LINK_DIR="$root/vendor/mujoco/lib" OPAC_ASSETS_DIR="$root/vendor/gymnasium/assets" \
    CARGO_TARGET_DIR="$target" "$cargo" test --quiet
