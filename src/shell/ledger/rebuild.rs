//! The ledger rebuilt from recordings, which are the evidence (the ledger is their index): each
//! recording replayed with the config attached to it and, for a campaign, judged against its
//! attached plan, exactly as `replay --report` does; its rows are those the live session wrote
//! (the session's key, identity and start are in the recording's metadata).

use crate::campaign::parse_plan;
use crate::ledger::{
    campaign_outcome, campaign_rows, run_rows, session_key, Identity, LedgerRows, SessionRow, SessionStart,
};
use crate::shell::recorder::sha256_hex;
use crate::shell::{reader, replayed};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RebuildError {
    #[error("{path}: {message}")]
    Recording { path: String, message: String },
}

/// A session as its recording holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rebuilt {
    pub session: SessionRow,
    /// One per trial, in order.
    pub trials: Vec<LedgerRows>,
}

/// The path a session's recording is kept under in the ledger: absolute, so a rebuild from
/// another working directory names the same file.
pub fn recording_path(path: &Path) -> String {
    std::fs::canonicalize(path)
        .unwrap_or_else(|_| path.to_path_buf())
        .display()
        .to_string()
}

/// One recording's session and trials.
pub fn from_recording(path: &Path) -> Result<Rebuilt, RebuildError> {
    let err = |message: String| RebuildError::Recording {
        path: path.display().to_string(),
        message,
    };
    let session = reader::read(path).map_err(|e| err(e.to_string()))?;
    if session.format != "mcap" {
        return Err(err(format!(
            "a {} CAN log, not a launchbench recording: it holds frames, no session or judged trials; the ledger \
             indexes the bench's own recordings (`launchbench replay LOG --config FILE --plan PLAN --report DIR` \
             judges a log's firings and writes them to the ledger)",
            session.format
        )));
    }
    if session.config_text.is_none() {
        return Err(err(
            "not a launchbench recording (an MCAP without a bench config attached): the ledger indexes the bench's \
             own recordings"
                .into(),
        ));
    }
    let bytes = crate::shell::input::read_bytes(path, &crate::shell::input::RECORDING)
        .map_err(|e| err(format!("cannot read it: {e}")))?;
    let recording_sha256 = sha256_hex(&bytes);
    drop(bytes);
    let cfg = crate::replay::session_config(&session, None).map_err(|e| err(e.to_string()))?;
    let plan = session
        .plan_text
        .as_deref()
        .map(|text| parse_plan(&format!("{} (attached plan.toml)", session.source), text))
        .transpose()
        .map_err(|e| err(e.to_string()))?;
    let meta = &session.metadata;
    let identity = Identity::from_metadata(meta);
    let command = meta
        .get("command")
        .cloned()
        .unwrap_or_else(|| if plan.is_some() { "accept" } else { "run" }.to_string());
    // A recording made before the ledger has no session key: one from its own hash.
    let key = meta
        .get("session")
        .cloned()
        .unwrap_or_else(|| session_key(&command, &[&recording_sha256]));
    let get = |k: &str| meta.get(k).cloned().unwrap_or_default();
    let started_ns = meta.get("started_ns").and_then(|t| t.parse().ok()).unwrap_or(0);
    let (config, config_sha256, dbc_sha256, software) =
        (get("config"), get("config_sha256"), get("dbc_sha256"), get("software"));
    let mut row = SessionStart {
        key: &key,
        command: &command,
        identity: &identity,
        plan: plan.as_ref(),
        config: &config,
        config_sha256: &config_sha256,
        dbc_sha256: &dbc_sha256,
        software: &software,
        started_ns,
    }
    .row();
    let outcome = crate::replay::replay(&session, cfg);
    let unit = identity.serial();
    let trials: Vec<LedgerRows> = match &plan {
        Some(plan) => {
            let (results, stopped) = replayed::judge(plan, &outcome, &session.launcher_stalls);
            row.outcome = campaign_outcome(plan, &results, stopped.is_some()).to_string();
            results.iter().map(|r| campaign_rows(&key, unit, r)).collect()
        }
        None => {
            row.outcome = "recorded".into();
            outcome.trials.iter().map(|t| run_rows(&key, unit, t)).collect()
        }
    };
    row.recording = Some(recording_path(path));
    row.recording_sha256 = Some(recording_sha256);
    Ok(Rebuilt { session: row, trials })
}

/// The recordings under `paths`: files as given, directories searched (not following links)
/// for `*.mcap`, sorted, each once.
pub fn recordings(paths: &[PathBuf]) -> std::io::Result<Vec<PathBuf>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>, depth: usize) -> std::io::Result<()> {
        if depth > 16 {
            return Ok(());
        }
        for e in std::fs::read_dir(dir)? {
            let e = e?;
            let t = e.file_type()?;
            let p = e.path();
            if t.is_dir() {
                walk(&p, out, depth + 1)?;
            } else if t.is_file() && p.extension().is_some_and(|x| x == "mcap") {
                out.push(p);
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    for p in paths {
        if std::fs::symlink_metadata(p)?.is_dir() {
            walk(p, &mut out, 0)?;
        } else {
            out.push(p.clone());
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}
