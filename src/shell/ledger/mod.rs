//! The trial ledger on disk: an SQLite database (WAL, one transaction per trial, the schema
//! versioned by `PRAGMA user_version` and migrated forward), its live writer (a thread, so a
//! slow or broken ledger never holds up a firing: `writer.rs`), and its rebuild from the
//! recordings, which are the evidence (`rebuild.rs`). The rows are the pure core's
//! (`ledger::rows`); what is read back feeds the pure statistics (`ledger::stats`).

pub mod parquet;
pub mod rebuild;
pub mod writer;

use crate::ledger::{FlagRow, LedgerRows, MeasurementRow, ParameterRow, SessionRow, SharedSession, TrialRow};
use rusqlite::{params, Connection, OptionalExtension};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The schema this build writes; a ledger of a newer one is refused, an older one migrated.
pub const SCHEMA_VERSION: i64 = 1;

/// The default ledger, in the working directory beside `recordings/`.
pub const DEFAULT_LEDGER: &str = "ledger.sqlite";

/// How long a writer waits for another's transaction (two benches on one ledger).
const BUSY_TIMEOUT: Duration = Duration::from_secs(30);

/// Migration `i` takes a ledger from version `i` to `i + 1`.
const MIGRATIONS: [&str; 1] = [SCHEMA_V1];

const SCHEMA_V1: &str = "
CREATE TABLE sessions (
    key TEXT PRIMARY KEY,
    command TEXT NOT NULL,
    campaign TEXT,
    plan_sha256 TEXT,
    config TEXT NOT NULL,
    config_sha256 TEXT NOT NULL,
    dbc_sha256 TEXT NOT NULL,
    software TEXT NOT NULL,
    unit TEXT,
    part_number TEXT,
    revision TEXT,
    station TEXT NOT NULL,
    operator TEXT,
    started_ns INTEGER NOT NULL,
    outcome TEXT NOT NULL,
    trials_planned INTEGER,
    recording TEXT,
    recording_sha256 TEXT
);
CREATE INDEX sessions_unit ON sessions(unit, started_ns);
CREATE TABLE trials (
    session TEXT NOT NULL REFERENCES sessions(key) ON DELETE CASCADE,
    idx INTEGER NOT NULL,
    unit TEXT,
    label TEXT NOT NULL,
    uav_mass_kg REAL NOT NULL,
    inflation_pressure_pa REAL NOT NULL,
    fired INTEGER NOT NULL,
    pass INTEGER,
    verdict TEXT,
    not_judged TEXT,
    release_ns INTEGER,
    launch_velocity_mps REAL,
    launch_velocity_u_mps REAL,
    twin_launch_velocity_mps REAL,
    max_overload_g REAL,
    max_overload_u_g REAL,
    launch_time_s REAL,
    launch_time_u_s REAL,
    cause TEXT,
    PRIMARY KEY (session, idx)
);
CREATE INDEX trials_unit ON trials(unit);
CREATE TABLE measurements (
    session TEXT NOT NULL,
    trial INTEGER NOT NULL,
    name TEXT NOT NULL,
    value REAL NOT NULL,
    uncertainty REAL,
    unit TEXT NOT NULL,
    low REAL,
    high REAL,
    pass INTEGER NOT NULL,
    PRIMARY KEY (session, trial, name),
    FOREIGN KEY (session, trial) REFERENCES trials(session, idx) ON DELETE CASCADE
);
CREATE INDEX measurements_name ON measurements(name);
CREATE TABLE flags (
    session TEXT NOT NULL,
    trial INTEGER NOT NULL,
    seq INTEGER NOT NULL,
    kind TEXT NOT NULL,
    t_ns INTEGER NOT NULL,
    since_release_s REAL NOT NULL,
    cause TEXT NOT NULL,
    statistic REAL,
    threshold REAL,
    detail TEXT NOT NULL,
    PRIMARY KEY (session, trial, seq),
    FOREIGN KEY (session, trial) REFERENCES trials(session, idx) ON DELETE CASCADE
);
CREATE TABLE parameters (
    session TEXT NOT NULL REFERENCES sessions(key) ON DELETE CASCADE,
    unit TEXT,
    key TEXT NOT NULL,
    value REAL NOT NULL,
    std_error REAL NOT NULL,
    si_unit TEXT NOT NULL,
    PRIMARY KEY (session, key)
);
";

#[derive(Debug, thiserror::Error)]
pub enum LedgerError {
    #[error("{path}: {message}")]
    Db { path: String, message: String },
    #[error("{path}: the ledger's schema is version {found}, newer than this launchbench's {SCHEMA_VERSION}: use the launchbench that wrote it, or a newer one")]
    Newer { path: String, found: i64 },
    #[error("{path}: not a launchbench ledger (an SQLite database with other tables)")]
    Foreign { path: String },
    #[error("{path}: no ledger there (none has been written yet)")]
    Missing { path: String },
}

/// An open ledger.
pub struct Ledger {
    conn: Connection,
    path: String,
}

impl Ledger {
    /// Opens the ledger at `path`, made if missing, migrated to [`SCHEMA_VERSION`] if older.
    pub fn open(path: &Path) -> Result<Ledger, LedgerError> {
        Self::open_with(path, true)
    }

    /// Opens an existing ledger to read (and migrate) it; a missing one is an error.
    pub fn open_existing(path: &Path) -> Result<Ledger, LedgerError> {
        if !path.exists() {
            return Err(LedgerError::Missing {
                path: path.display().to_string(),
            });
        }
        Self::open_with(path, false)
    }

    fn open_with(path: &Path, create: bool) -> Result<Ledger, LedgerError> {
        let name = path.display().to_string();
        let e = |err: rusqlite::Error| db_error(&name, err);
        if let Ok(meta) = std::fs::symlink_metadata(path) {
            if !meta.file_type().is_file() {
                return Err(LedgerError::Db {
                    path: name,
                    message: "not a regular file".into(),
                });
            }
        }
        use rusqlite::OpenFlags as F;
        let flags = F::SQLITE_OPEN_READ_WRITE
            | F::SQLITE_OPEN_NO_MUTEX
            | F::SQLITE_OPEN_NOFOLLOW
            | if create { F::SQLITE_OPEN_CREATE } else { F::empty() };
        let conn = Connection::open_with_flags(path, flags).map_err(e)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(e)?;
        let mut ledger = Ledger { conn, path: name };
        ledger.prepare()?;
        Ok(ledger)
    }

    fn err(&self) -> impl Fn(rusqlite::Error) -> LedgerError + '_ {
        move |err| db_error(&self.path, err)
    }

    /// WAL (readers never block the writer, a crash loses at most the open transaction),
    /// foreign keys, and the schema brought to [`SCHEMA_VERSION`].
    fn prepare(&mut self) -> Result<(), LedgerError> {
        let path = self.path.clone();
        let e = |err| db_error(&path, err);
        // Reading the version first also tells an SQLite file from any other.
        let found: i64 = self
            .conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .map_err(e)?;
        if found > SCHEMA_VERSION {
            return Err(LedgerError::Newer { path, found });
        }
        self.conn
            .query_row("PRAGMA journal_mode = WAL", [], |_| Ok(()))
            .map_err(e)?;
        // In WAL, NORMAL syncs at checkpoints, not at every commit: a crash of the process
        // loses nothing committed, a power cut may lose the last trials (their recording holds
        // them: `ledger rebuild`), and a trial's commit costs no fsync (1 700 trials/s with
        // FULL on this machine's disk, benches/ledger.rs).
        self.conn
            .execute_batch("PRAGMA foreign_keys = ON; PRAGMA synchronous = NORMAL")
            .map_err(e)?;
        if found == SCHEMA_VERSION {
            return Ok(());
        }
        let tx = self
            .conn
            .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
            .map_err(e)?;
        // Another writer may have migrated it meanwhile.
        let now: i64 = tx.query_row("PRAGMA user_version", [], |r| r.get(0)).map_err(e)?;
        if now == 0 {
            let tables: i64 = tx
                .query_row("SELECT count(*) FROM sqlite_master WHERE type = 'table'", [], |r| {
                    r.get(0)
                })
                .map_err(e)?;
            if tables > 0 {
                return Err(LedgerError::Foreign { path });
            }
        }
        for (v, sql) in MIGRATIONS.iter().enumerate().skip(now as usize) {
            tx.execute_batch(sql).map_err(e)?;
            tx.execute_batch(&format!("PRAGMA user_version = {}", v + 1))
                .map_err(e)?;
        }
        tx.commit().map_err(e)
    }

    pub fn path(&self) -> &str {
        &self.path
    }

    /// The schema version of the open ledger.
    pub fn version(&self) -> Result<i64, LedgerError> {
        self.conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .map_err(self.err())
    }

    /// Writes a session's row; a session of the same key (the same session rebuilt, or
    /// re-judged alike) is replaced with all its trials, which are then written again.
    pub fn begin_session(&mut self, s: &SessionRow) -> Result<(), LedgerError> {
        let path = self.path.clone();
        let e = |err| db_error(&path, err);
        let tx = self
            .conn
            .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
            .map_err(e)?;
        tx.execute("DELETE FROM sessions WHERE key = ?1", [&s.key]).map_err(e)?;
        tx.execute(
            "INSERT INTO sessions (key, command, campaign, plan_sha256, config, config_sha256, dbc_sha256, software,
                 unit, part_number, revision, station, operator, started_ns, outcome, trials_planned, recording,
                 recording_sha256)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18)",
            params![
                s.key,
                s.command,
                s.campaign,
                s.plan_sha256,
                s.config,
                s.config_sha256,
                s.dbc_sha256,
                s.software,
                s.unit,
                s.part_number,
                s.revision,
                s.station,
                s.operator,
                s.started_ns,
                s.outcome,
                s.trials_planned,
                s.recording,
                s.recording_sha256
            ],
        )
        .map_err(e)?;
        tx.commit().map_err(e)
    }

    /// A session's outcome and recording, once it is over.
    pub fn finish_session(
        &mut self,
        key: &str,
        outcome: &str,
        recording: Option<(&str, &str)>,
    ) -> Result<(), LedgerError> {
        let (rec, sha) = recording.unzip();
        self.conn
            .execute(
                "UPDATE sessions SET outcome = ?2, recording = coalesce(?3, recording),
                     recording_sha256 = coalesce(?4, recording_sha256) WHERE key = ?1",
                params![key, outcome, rec, sha],
            )
            .map(|_| ())
            .map_err(self.err())
    }

    /// One trial's rows (or a fit's parameters), in one transaction: all or none.
    pub fn add(&mut self, rows: &LedgerRows) -> Result<(), LedgerError> {
        self.add_all(std::slice::from_ref(rows))
    }

    /// Several trials' rows in one transaction (a rebuilt session's: all or none).
    pub fn add_all(&mut self, all: &[LedgerRows]) -> Result<(), LedgerError> {
        let path = self.path.clone();
        let e = |err| db_error(&path, err);
        let tx = self
            .conn
            .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
            .map_err(e)?;
        for rows in all {
            for t in &rows.trials {
                tx.prepare_cached(
                "INSERT OR REPLACE INTO trials (session, idx, unit, label, uav_mass_kg, inflation_pressure_pa, fired,
                     pass, verdict, not_judged, release_ns, launch_velocity_mps, launch_velocity_u_mps,
                     twin_launch_velocity_mps, max_overload_g, max_overload_u_g, launch_time_s, launch_time_u_s, cause)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19)",
            )
            .map_err(e)?
            .execute(params![
                t.session,
                t.idx,
                t.unit,
                t.label,
                t.uav_mass_kg,
                t.inflation_pressure_pa,
                t.fired,
                t.pass,
                t.verdict,
                t.not_judged,
                t.release_ns,
                t.launch_velocity_mps,
                t.launch_velocity_u_mps,
                t.twin_launch_velocity_mps,
                t.max_overload_g,
                t.max_overload_u_g,
                t.launch_time_s,
                t.launch_time_u_s,
                t.cause
            ])
            .map_err(e)?;
            }
            for m in &rows.measurements {
                tx.prepare_cached(
                "INSERT OR REPLACE INTO measurements (session, trial, name, value, uncertainty, unit, low, high, pass)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            )
            .map_err(e)?
            .execute(params![
                m.session,
                m.trial,
                m.name,
                m.value,
                m.uncertainty,
                m.unit,
                m.low,
                m.high,
                m.pass
            ])
            .map_err(e)?;
            }
            for f in &rows.flags {
                tx.prepare_cached(
                    "INSERT OR REPLACE INTO flags (session, trial, seq, kind, t_ns, since_release_s, cause, statistic,
                     threshold, detail)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
                )
                .map_err(e)?
                .execute(params![
                    f.session,
                    f.trial,
                    f.seq,
                    f.kind,
                    f.t_ns,
                    f.since_release_s,
                    f.cause,
                    f.statistic,
                    f.threshold,
                    f.detail
                ])
                .map_err(e)?;
            }
            for p in &rows.parameters {
                tx.prepare_cached(
                    "INSERT OR REPLACE INTO parameters (session, unit, key, value, std_error, si_unit)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                )
                .map_err(e)?
                .execute(params![p.session, p.unit, p.key, p.value, p.std_error, p.si_unit])
                .map_err(e)?;
            }
        }
        tx.commit().map_err(e)
    }

    /// Every session, oldest first (`unit`: of that unit only).
    pub fn sessions(&self, unit: Option<&str>) -> Result<Vec<SessionRow>, LedgerError> {
        let mut st = self
            .conn
            .prepare(
                "SELECT key, command, campaign, plan_sha256, config, config_sha256, dbc_sha256, software, unit,
                     part_number, revision, station, operator, started_ns, outcome, trials_planned, recording,
                     recording_sha256
                 FROM sessions WHERE ?1 IS NULL OR unit = ?1 ORDER BY started_ns, key",
            )
            .map_err(self.err())?;
        let rows = st
            .query_map([unit], |r| {
                Ok(SessionRow {
                    key: r.get(0)?,
                    command: r.get(1)?,
                    campaign: r.get(2)?,
                    plan_sha256: r.get(3)?,
                    config: r.get(4)?,
                    config_sha256: r.get(5)?,
                    dbc_sha256: r.get(6)?,
                    software: r.get(7)?,
                    unit: r.get(8)?,
                    part_number: r.get(9)?,
                    revision: r.get(10)?,
                    station: r.get(11)?,
                    operator: r.get(12)?,
                    started_ns: r.get(13)?,
                    outcome: r.get(14)?,
                    trials_planned: r.get(15)?,
                    recording: r.get(16)?,
                    recording_sha256: r.get(17)?,
                })
            })
            .map_err(self.err())?;
        rows.collect::<Result<_, _>>().map_err(self.err())
    }

    /// Every trial, in session order then trial order; filtered by `f`. One query over the
    /// trials, joined to the sessions read once.
    pub fn trials(&self, f: &TrialFilter) -> Result<Vec<(SharedSession, TrialRow)>, LedgerError> {
        let sessions = self.admitted(f)?;
        let mut st = self
            .conn
            .prepare(
                "SELECT t.session, t.idx, t.unit, t.label, t.uav_mass_kg, t.inflation_pressure_pa, t.fired, t.pass,
                     t.verdict, t.not_judged, t.release_ns, t.launch_velocity_mps, t.launch_velocity_u_mps,
                     t.twin_launch_velocity_mps, t.max_overload_g, t.max_overload_u_g, t.launch_time_s,
                     t.launch_time_u_s, t.cause
                 FROM trials t JOIN sessions s ON s.key = t.session ORDER BY s.started_ns, s.key, t.idx",
            )
            .map_err(self.err())?;
        let rows = st
            .query_map([], |r| {
                Ok(TrialRow {
                    session: r.get(0)?,
                    idx: r.get(1)?,
                    unit: r.get(2)?,
                    label: r.get(3)?,
                    uav_mass_kg: r.get(4)?,
                    inflation_pressure_pa: r.get(5)?,
                    fired: r.get(6)?,
                    pass: r.get(7)?,
                    verdict: r.get(8)?,
                    not_judged: r.get(9)?,
                    release_ns: r.get(10)?,
                    launch_velocity_mps: r.get(11)?,
                    launch_velocity_u_mps: r.get(12)?,
                    twin_launch_velocity_mps: r.get(13)?,
                    max_overload_g: r.get(14)?,
                    max_overload_u_g: r.get(15)?,
                    launch_time_s: r.get(16)?,
                    launch_time_u_s: r.get(17)?,
                    cause: r.get(18)?,
                })
            })
            .map_err(self.err())?;
        self.joined(rows, &sessions)
    }

    /// Rows read, each with its session, those of sessions not admitted left out.
    fn joined<R: SessionOf>(
        &self,
        rows: impl Iterator<Item = rusqlite::Result<R>>,
        sessions: &std::collections::HashMap<String, SharedSession>,
    ) -> Result<Vec<(SharedSession, R)>, LedgerError> {
        let mut out = Vec::new();
        for r in rows {
            let r = r.map_err(self.err())?;
            if let Some(s) = sessions.get(r.session()) {
                out.push((s.clone(), r));
            }
        }
        Ok(out)
    }

    /// The sessions `f` admits, by key.
    fn admitted(&self, f: &TrialFilter) -> Result<std::collections::HashMap<String, SharedSession>, LedgerError> {
        Ok(self
            .sessions(f.unit.as_deref())?
            .into_iter()
            .filter(|s| f.admits(s))
            .map(|s| (s.key.clone(), SharedSession::new(s)))
            .collect())
    }

    /// Every measurement of the sessions `f` admits, in session, trial and name order.
    pub fn measurements(&self, f: &TrialFilter) -> Result<Vec<(SharedSession, MeasurementRow)>, LedgerError> {
        let sessions = self.admitted(f)?;
        let mut st = self
            .conn
            .prepare(
                "SELECT m.session, m.trial, m.name, m.value, m.uncertainty, m.unit, m.low, m.high, m.pass
                 FROM measurements m JOIN sessions s ON s.key = m.session
                 ORDER BY s.started_ns, s.key, m.trial, m.name",
            )
            .map_err(self.err())?;
        let rows = st
            .query_map([], |r| {
                Ok(MeasurementRow {
                    session: r.get(0)?,
                    trial: r.get(1)?,
                    name: r.get(2)?,
                    value: r.get(3)?,
                    uncertainty: r.get(4)?,
                    unit: r.get(5)?,
                    low: r.get(6)?,
                    high: r.get(7)?,
                    pass: r.get(8)?,
                })
            })
            .map_err(self.err())?;
        self.joined(rows, &sessions)
    }

    /// Every flag, in session, trial and raising order.
    pub fn flags(&self) -> Result<Vec<FlagRow>, LedgerError> {
        let mut st = self
            .conn
            .prepare(
                "SELECT f.session, f.trial, f.seq, f.kind, f.t_ns, f.since_release_s, f.cause, f.statistic,
                     f.threshold, f.detail
                 FROM flags f JOIN sessions s ON s.key = f.session ORDER BY s.started_ns, f.session, f.trial, f.seq",
            )
            .map_err(self.err())?;
        let rows = st
            .query_map([], |r| {
                Ok(FlagRow {
                    session: r.get(0)?,
                    trial: r.get(1)?,
                    seq: r.get(2)?,
                    kind: r.get(3)?,
                    t_ns: r.get(4)?,
                    since_release_s: r.get(5)?,
                    cause: r.get(6)?,
                    statistic: r.get(7)?,
                    threshold: r.get(8)?,
                    detail: r.get(9)?,
                })
            })
            .map_err(self.err())?;
        rows.collect::<Result<_, _>>().map_err(self.err())
    }

    /// Every identified parameter, oldest session first (`unit`: of that unit only).
    pub fn parameters(&self, unit: Option<&str>) -> Result<Vec<(SharedSession, ParameterRow)>, LedgerError> {
        let mut st = self
            .conn
            .prepare(
                "SELECT session, unit, key, value, std_error, si_unit FROM parameters WHERE session = ?1 ORDER BY key",
            )
            .map_err(self.err())?;
        let mut out = Vec::new();
        for s in self.sessions(unit)?.into_iter().map(SharedSession::new) {
            let rows = st
                .query_map([&s.key], |r| {
                    Ok(ParameterRow {
                        session: r.get(0)?,
                        unit: r.get(1)?,
                        key: r.get(2)?,
                        value: r.get(3)?,
                        std_error: r.get(4)?,
                        si_unit: r.get(5)?,
                    })
                })
                .map_err(self.err())?;
            for p in rows {
                out.push((s.clone(), p.map_err(self.err())?));
            }
        }
        Ok(out)
    }

    /// Whether a session of this key is in the ledger.
    pub fn has_session(&self, key: &str) -> Result<bool, LedgerError> {
        self.conn
            .query_row("SELECT 1 FROM sessions WHERE key = ?1", [key], |_| Ok(()))
            .optional()
            .map(|r| r.is_some())
            .map_err(self.err())
    }
}

/// A row that names its session.
trait SessionOf {
    fn session(&self) -> &str;
}

impl SessionOf for TrialRow {
    fn session(&self) -> &str {
        &self.session
    }
}

impl SessionOf for MeasurementRow {
    fn session(&self) -> &str {
        &self.session
    }
}

/// Which sessions' trials a query reads.
#[derive(Debug, Clone, Default)]
pub struct TrialFilter {
    pub unit: Option<String>,
    /// Started at or after (unix ns).
    pub since_ns: Option<i64>,
    pub campaign: Option<String>,
    pub plan_sha256: Option<String>,
    /// Sessions of these commands only (empty: all).
    pub commands: Vec<String>,
}

impl TrialFilter {
    fn admits(&self, s: &SessionRow) -> bool {
        self.since_ns.is_none_or(|t| s.started_ns >= t)
            && self.campaign.as_ref().is_none_or(|c| s.campaign.as_ref() == Some(c))
            && self
                .plan_sha256
                .as_ref()
                .is_none_or(|p| s.plan_sha256.as_ref() == Some(p))
            && (self.commands.is_empty() || self.commands.contains(&s.command))
    }
}

fn db_error(path: &str, err: rusqlite::Error) -> LedgerError {
    let message = match &err {
        rusqlite::Error::SqliteFailure(f, _) if f.code == rusqlite::ErrorCode::NotADatabase => {
            "not a ledger (not an SQLite database)".to_string()
        }
        rusqlite::Error::SqliteFailure(f, _) if f.code == rusqlite::ErrorCode::DatabaseBusy => {
            format!(
                "busy: another writer held it for more than {} s",
                BUSY_TIMEOUT.as_secs()
            )
        }
        other => crate::excerpt::escape(&other.to_string()),
    };
    LedgerError::Db {
        path: path.to_string(),
        message,
    }
}

/// This machine's host name, the default station.
pub fn host_name() -> String {
    // A kernel file, not a user's input: read as `report::kernel` reads the kernel's release.
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().chars().take(256).collect())
        .unwrap_or_default()
}

/// A new session's key: unique to this start (time, station, process), kept in the recording.
pub fn new_session_key(command: &str, station: &str, started_ns: u64) -> String {
    crate::ledger::session_key(
        command,
        &[&started_ns.to_string(), station, &std::process::id().to_string()],
    )
}

/// Where a command writes its ledger rows: a file, or nowhere (`--no-ledger`).
#[derive(Debug, Clone, PartialEq)]
pub enum LedgerChoice {
    File(PathBuf),
    None,
}
