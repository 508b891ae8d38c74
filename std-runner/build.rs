//! Records the git commit the binary is built from as `CONFLUENT_GIT_COMMIT`, with
//! `-dirty` when the compiled sources differ from it: `confluent bench` prints it,
//! since a timing means little without the code it timed. Outside a git checkout
//! (a source archive) nothing is set and the bench names no commit.

use std::process::Command;

/// What the binary is compiled from, relative to this crate: watched, and compared
/// with the commit for `-dirty`.
const SOURCES: [&str; 5] = ["src", "build.rs", "Cargo.toml", "../core", "../Cargo.lock"];

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    let text = text.trim();
    (out.status.success() && !text.is_empty()).then(|| text.to_string())
}

fn main() {
    for s in SOURCES {
        println!("cargo::rerun-if-changed={s}");
    }
    // HEAD names the branch; the reflog grows on every commit, checkout and reset,
    // even when the branch's own ref is packed.
    for file in ["HEAD", "logs/HEAD"] {
        if let Some(p) = git(&["rev-parse", "--git-path", file])
            && std::path::Path::new(&p).exists()
        {
            println!("cargo::rerun-if-changed={p}");
        }
    }
    let Some(commit) = git(&["rev-parse", "--short=12", "HEAD"]) else {
        return;
    };
    // No optional locks: a build must never hold the index lock a user's own git
    // command (a commit while cargo builds) then fails on.
    let mut status = vec![
        "--no-optional-locks",
        "status",
        "--porcelain",
        "--untracked-files=no",
        "--",
    ];
    status.extend(SOURCES);
    let dirty = git(&status).is_some();
    let suffix = if dirty { "-dirty" } else { "" };
    println!("cargo::rustc-env=CONFLUENT_GIT_COMMIT={commit}{suffix}");
}
