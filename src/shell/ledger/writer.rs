//! The live session's ledger writer: a thread of its own that owns the database, fed through a
//! channel, so a slow or broken ledger (locked by another bench, on a full disk) never holds up
//! the bench loop or a firing. The recording is the evidence: what the writer could not write
//! it reports at the end, and `ledger rebuild` restores from the recording.

use super::{Ledger, LedgerError};
use crate::bench::Bench;
use crate::bench::Record;
use crate::campaign::{Campaign, Controller, SessionCounters};
use crate::can::Frame;
use crate::ledger::{campaign_rows, LedgerRows, SessionRow};
use std::path::Path;
use std::sync::mpsc::{channel, Sender};

enum Msg {
    Session(Box<SessionRow>),
    Rows(String, Box<LedgerRows>),
    Finish {
        key: String,
        outcome: String,
        recording: Option<(String, String)>,
    },
}

/// Handle to the writer thread.
pub struct LedgerWriter {
    tx: Option<Sender<Msg>>,
    handle: Option<std::thread::JoinHandle<Vec<String>>>,
    path: String,
}

impl LedgerWriter {
    /// Opens the ledger (made or migrated) and starts its thread. An error here is said
    /// before the session starts; the caller decides whether to go on without it.
    pub fn start(path: &Path) -> Result<Self, LedgerError> {
        Self::start_with(path, None)
    }

    /// [`LedgerWriter::start`], writing the session's row first, in the caller's thread: a
    /// live session's before its bus opens, so the database's first work (and, in an emulated
    /// machine, its code's first run) is done before the bench loop needs the CPU.
    pub fn start_with(path: &Path, first: Option<&SessionRow>) -> Result<Self, LedgerError> {
        let mut ledger = Ledger::open(path)?;
        // The ledger's name as said (a URL without its password).
        let name = ledger.path().to_string();
        if let Some(s) = first {
            ledger.begin_session(s)?;
        }
        let (tx, rx) = channel::<Msg>();
        let handle = std::thread::Builder::new()
            .name("ledger".into())
            .spawn(move || {
                let mut problems = Vec::new();
                for m in rx {
                    let (what, r) = match m {
                        Msg::Session(s) => ("the session's row".to_string(), ledger.begin_session(&s)),
                        Msg::Rows(what, rows) => (what, ledger.add(&rows)),
                        Msg::Finish {
                            key,
                            outcome,
                            recording,
                        } => (
                            "the session's outcome".to_string(),
                            ledger.finish_session(
                                &key,
                                &outcome,
                                recording.as_ref().map(|(p, s)| (p.as_str(), s.as_str())),
                            ),
                        ),
                    };
                    if let Err(e) = r {
                        problems.push(format!("{what} not written: {e}"));
                    }
                }
                problems
            })
            .map_err(|e| LedgerError::Db {
                path: name.clone(),
                message: format!("cannot start its writer: {e}"),
            })?;
        Ok(LedgerWriter {
            tx: Some(tx),
            handle: Some(handle),
            path: name,
        })
    }

    pub fn path(&self) -> &str {
        &self.path
    }

    fn send(&self, m: Msg) {
        if let Some(tx) = &self.tx {
            // A writer that died has said why in its problems; the session goes on.
            let _ = tx.send(m);
        }
    }

    pub fn session(&self, s: SessionRow) {
        self.send(Msg::Session(Box::new(s)));
    }

    /// One trial's rows (`what` names it in a problem), one transaction.
    pub fn rows(&self, what: String, rows: LedgerRows) {
        self.send(Msg::Rows(what, Box::new(rows)));
    }

    pub fn finish_session(&self, key: &str, outcome: &str, recording: Option<(String, String)>) {
        self.send(Msg::Finish {
            key: key.to_string(),
            outcome: outcome.to_string(),
            recording,
        });
    }

    /// Waits for everything sent to be written; returns what could not be.
    pub fn close(mut self) -> Vec<String> {
        drop(self.tx.take());
        match self.handle.take().map(|h| h.join()) {
            Some(Ok(problems)) => problems,
            Some(Err(_)) => vec!["the ledger's writer stopped unexpectedly".into()],
            None => Vec::new(),
        }
    }
}

/// A campaign whose judged trials go to the ledger as they are judged, one transaction each (a
/// crash loses at most the trial in progress); without a writer, the campaign alone.
pub struct LedgeredCampaign<'a> {
    pub campaign: &'a mut Campaign,
    writer: Option<&'a LedgerWriter>,
    session: String,
    unit: Option<String>,
    written: usize,
}

impl<'a> LedgeredCampaign<'a> {
    pub fn new(
        campaign: &'a mut Campaign,
        writer: Option<&'a LedgerWriter>,
        session: &str,
        unit: Option<&str>,
    ) -> Self {
        LedgeredCampaign {
            campaign,
            writer,
            session: session.to_string(),
            unit: unit.map(str::to_string),
            written: 0,
        }
    }
}

impl Controller for LedgeredCampaign<'_> {
    fn on_tick(
        &mut self,
        now_ns: u64,
        bench: &mut Bench,
        session: SessionCounters,
        records: &mut Vec<Record>,
        send: &mut Vec<Frame>,
    ) -> bool {
        let go = self.campaign.on_tick(now_ns, bench, session, records, send);
        let Some(writer) = self.writer else { return go };
        while let Some(r) = self.campaign.results.get(self.written) {
            let what = format!("trial {}", r.planned.index);
            writer.rows(what, campaign_rows(&self.session, self.unit.as_deref(), r));
            self.written += 1;
        }
        go
    }

    fn launcher_stall(&mut self, stall: crate::bench::record::LauncherStall) {
        self.campaign.launcher_stall(stall);
    }
}

impl LedgerWriter {
    /// A whole judged report as one session (`replay --report`: a recording re-judged): its
    /// key from the recording, config and plan it judged with, so the same judgement again
    /// replaces itself. Returns the key.
    pub fn report(
        &self,
        command: &str,
        identity: &crate::ledger::Identity,
        report: &crate::shell::report::CampaignReport,
        config_origin: &str,
        recording: &Path,
    ) -> String {
        let t = &report.trace;
        let key = crate::ledger::session_key(command, &[&t.recording_sha256, &t.config_sha256, &t.plan_sha256]);
        self.session(
            crate::ledger::SessionStart {
                key: &key,
                command,
                identity,
                plan: Some(&report.plan),
                config: config_origin,
                config_sha256: &t.config_sha256,
                dbc_sha256: &t.dbc_sha256,
                software: &t.software,
                started_ns: crate::shell::unix_time_ns() as i64,
            }
            .row(),
        );
        for r in &report.results {
            self.rows(
                format!("trial {}", r.planned.index),
                campaign_rows(&key, identity.serial(), r),
            );
        }
        let stopped = report.stopped.is_some();
        let outcome = crate::ledger::campaign_outcome(&report.plan, &report.results, stopped);
        self.finish_session(
            &key,
            outcome,
            Some((super::rebuild::recording_path(recording), t.recording_sha256.clone())),
        );
        key
    }
}
