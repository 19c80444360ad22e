//! Puts the git commit into the binary (for the traceability of reports and recordings).
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-changed=.git/HEAD");
    println!("cargo:rerun-if-changed=.git/index");
    let out = Command::new("git").args(["rev-parse", "HEAD"]).output();
    if let Some(o) = out.ok().filter(|o| o.status.success()) {
        let commit = String::from_utf8_lossy(&o.stdout).trim().to_string();
        let dirty = Command::new("git")
            .args(["status", "--porcelain", "--untracked-files=no"])
            .output()
            .is_ok_and(|o| !o.stdout.is_empty());
        let suffix = if dirty { "-dirty" } else { "" };
        println!("cargo:rustc-env=LAUNCHBENCH_GIT_COMMIT={commit}{suffix}");
    }
}
