//! The tree's promise, checked: everything outside `src/shell/` and `src/bin/` is pure — it
//! imports no shell and touches no socket, file, thread or clock — so live runs, replays and
//! tests share one path. The bench core does not reach into the emulator either, and the CLI's
//! subcommands do not import each other.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code of a file without its `#[cfg(test)]` module (tests may use anything).
fn code(p: &Path) -> String {
    let s = std::fs::read_to_string(p).unwrap();
    match s.find("#[cfg(test)]") {
        Some(i) => s[..i].to_string(),
        None => s,
    }
}

const IO: [&str; 9] = [
    "crate::shell",
    "std::fs",
    "std::net",
    "std::thread",
    "tokio",
    "Instant::now",
    "SystemTime",
    "std::io::stdin",
    "libc::",
];

#[test]
fn pure_modules_import_no_shell_and_do_no_io() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut pure = 0;
    let mut found = Vec::new();
    for p in &files {
        let rel = p.strip_prefix(&src).unwrap().to_string_lossy().replace('\\', "/");
        if rel.starts_with("shell/") || rel.starts_with("bin/") {
            continue;
        }
        pure += 1;
        let text = code(p);
        for (n, line) in text.lines().enumerate() {
            let line = line.trim_start();
            if line.starts_with("//") {
                continue;
            }
            for bad in IO {
                if line.contains(bad) {
                    found.push(format!("src/{rel}:{}: {bad}", n + 1));
                }
            }
        }
    }
    assert!(pure > 20, "only {pure} pure files found: has the tree moved?");
    assert!(
        found.is_empty(),
        "pure modules doing I/O or importing a shell:\n{}",
        found.join("\n")
    );
}

/// What each pure layer may import of the crate (beyond itself). The bench knows nothing of
/// the emulator, the config file or the campaign; the codec knows nothing of our contract.
const LAYERS: [(&str, &[&str]); 15] = [
    ("model", &[]),
    ("can", &[]),
    ("protocol", &["can"]),
    ("bench", &["model", "can", "protocol"]),
    ("launcher", &["model", "can", "protocol"]),
    ("config", &["model", "bench", "can", "protocol"]),
    ("campaign", &["bench", "can", "protocol", "config"]),
    ("design", &["model", "config"]),
    (
        "lockstep",
        &["bench", "launcher", "campaign", "can", "config", "protocol"],
    ),
    ("topics", &["bench", "can"]),
    ("replay", &["bench", "can", "config", "topics"]),
    ("identify", &["bench", "can", "config", "model", "protocol", "replay"]),
    ("survey", &["can", "protocol"]),
    // The ledger's rows come from judged campaigns and fits; its statistics use the bench's quantiles
    // and the power run's binomial intervals.
    ("ledger", &["bench", "campaign", "config", "identify", "power"]),
    (
        "power",
        &[
            "lockstep", "bench", "launcher", "campaign", "config", "can", "protocol", "model",
        ],
    ),
];

#[test]
fn each_pure_layer_imports_only_the_layers_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut bad = Vec::new();
    for (layer, allowed) in LAYERS {
        let dir = src.join(layer);
        let mut files = Vec::new();
        if dir.is_dir() {
            rust_files(&dir, &mut files);
        } else {
            files.push(src.join(format!("{layer}.rs")));
        }
        assert!(!files.is_empty() && files[0].exists(), "no {layer} in src/");
        for p in files {
            let text = code(&p);
            for (i, _) in text.match_indices("crate::") {
                let name: String = text[i + 7..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                // `excerpt` (foreign text quoted safely) and `calendar` (UTC dates) are leaves
                // every layer may use.
                if name != layer
                    && !["excerpt", "calendar"].contains(&name.as_str())
                    && !allowed.contains(&name.as_str())
                {
                    bad.push(format!("{}: crate::{name}", p.strip_prefix(&src).unwrap().display()));
                }
            }
        }
    }
    bad.sort();
    bad.dedup();
    assert!(
        bad.is_empty(),
        "imports against the layering (docs/ARCHITECTURE.md):\n{}",
        bad.join("\n")
    );
}

/// The crate modules a piece of code names: `crate::NAME` and `super::NAME`, also each item of
/// a `crate::{a, b::c}` group.
fn modules_named(text: &str) -> Vec<String> {
    let ident = |s: &str| -> String {
        s.trim_start()
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut names = Vec::new();
    for prefix in ["crate::", "super::"] {
        for (i, _) in text.match_indices(prefix) {
            let rest = &text[i + prefix.len()..];
            match rest.strip_prefix('{') {
                Some(group) => {
                    let group = &group[..group.find('}').unwrap_or(group.len())];
                    names.extend(group.split(',').map(ident));
                }
                None => names.push(ident(rest)),
            }
        }
    }
    names.retain(|n| !n.is_empty());
    names
}

#[test]
fn module_names_are_found_in_paths_and_groups() {
    let text = "use crate::common::Force;\nuse crate::{run, accept::x};\nlet y = super::replay::f();";
    assert_eq!(modules_named(text), ["common", "run", "accept", "replay"]);
}

/// A subcommand's module (src/bin/launchbench/) uses the library, `common` and what main.rs
/// shares, never another subcommand's module: what two subcommands need belongs below the CLI
/// (docs/ARCHITECTURE.md, "Where a subcommand's logic goes"). `common` imports none of them.
#[test]
fn no_subcommand_module_imports_another() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/bin/launchbench");
    let mut files = Vec::new();
    rust_files(&dir, &mut files);
    let module = |p: &Path| p.file_stem().unwrap().to_string_lossy().into_owned();
    let modules: Vec<String> = files.iter().map(|p| module(p)).filter(|m| m != "main").collect();
    assert!(
        ["common", "run", "accept", "replay"]
            .iter()
            .all(|m| modules.iter().any(|x| x == m)),
        "the CLI's modules moved: {modules:?}"
    );
    let mut bad = Vec::new();
    for p in &files {
        let me = module(p);
        if me == "main" {
            continue;
        }
        for name in modules_named(&code(p)) {
            if name != me && name != "common" && modules.contains(&name) {
                bad.push(format!("src/bin/launchbench/{me}.rs: crate::{name}"));
            }
        }
    }
    bad.sort();
    bad.dedup();
    assert!(
        bad.is_empty(),
        "subcommand modules importing each other (move the shared part into the library or common.rs):\n{}",
        bad.join("\n")
    );
}
