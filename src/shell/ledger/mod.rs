//! The trial ledger on disk or on a server: an SQLite file (WAL, one transaction per trial,
//! the schema versioned by `PRAGMA user_version` and migrated forward: `sqlite.rs`) or a
//! PostgreSQL database a lab's benches share (`postgres.rs`); the schema, the statements and
//! the rows' mapping written once for both (`sql.rs`); its live writer (a thread, so a slow or
//! broken ledger never holds up a firing: `writer.rs`), and its rebuild from the recordings,
//! which are the evidence (`rebuild.rs`). The rows are the pure core's (`ledger::rows`); what
//! is read back feeds the pure statistics (`ledger::stats`).

pub mod dashboard;
pub mod parquet;
pub mod rebuild;
pub mod writer;

mod postgres;
mod sql;
mod sqlite;

use crate::ledger::analysis::{CapabilityGroups, CapabilityRow, Figure, SessionOrder};
use crate::ledger::{FlagRow, LedgerRows, MeasurementRow, ParameterRow, SessionRow, SharedSession, TrialRow};
use sql::{Cell, Dialect, Row};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The schema this build writes; a ledger of a newer one is refused, an older one migrated.
pub const SCHEMA_VERSION: i64 = 2;

/// The default ledger, in the working directory beside `recordings/`.
pub const DEFAULT_LEDGER: &str = "ledger.sqlite";

#[derive(Debug, thiserror::Error)]
pub enum LedgerError {
    #[error("{path}: {message}")]
    Db { path: String, message: String },
    #[error("{path}: the ledger's schema is version {found}, newer than this launchbench's {SCHEMA_VERSION}: use the launchbench that wrote it, or a newer one")]
    Newer { path: String, found: i64 },
    #[error("{path}: not a launchbench ledger (a database with other tables)")]
    Foreign { path: String },
    #[error("{path}: no ledger there (none has been written yet)")]
    Missing { path: String },
}

/// Where a ledger is: `--ledger` and `LAUNCHBENCH_LEDGER` take a path, which is a
/// PostgreSQL database when it is a `postgres://` or `postgresql://` URL (a file of such a
/// name is `./postgres://…`).
#[derive(Debug, Clone, PartialEq)]
pub enum Location {
    Sqlite(PathBuf),
    /// The URL (libpq's form: `postgres://user[:password]@host[:port]/database[?…]`).
    Postgres(String),
}

impl Location {
    pub fn of(path: &Path) -> Location {
        match path.to_str() {
            Some(url) if url.starts_with("postgres://") || url.starts_with("postgresql://") => {
                Location::Postgres(url.to_string())
            }
            _ => Location::Sqlite(path.to_path_buf()),
        }
    }

    /// The ledger's name as said in messages: the path, or the URL without its password.
    pub fn name(&self) -> String {
        match self {
            Location::Sqlite(p) => p.display().to_string(),
            Location::Postgres(url) => postgres::redacted(url),
        }
    }
}

/// The ledger at `path` as said in messages (a URL's password left out).
pub fn ledger_name(path: &Path) -> String {
    Location::of(path).name()
}

/// What a store could not do: its message, and whether the transaction may simply be run
/// again (PostgreSQL's serialization failure or deadlock).
pub(crate) struct Fail {
    message: String,
    retry: bool,
}

/// A transaction of a store.
trait Tx {
    fn execute(&mut self, sql: &str, params: &[Cell]) -> Result<u64, Fail>;
}

/// A database behind a [`Ledger`]: statements in the `?N` form of `sql.rs`, each store putting
/// them in its dialect.
trait Store: Send {
    fn dialect(&self) -> Dialect;
    fn version(&self) -> Result<i64, LedgerError>;
    /// Runs `sql`, calling `each` on every row in order.
    fn query(
        &self,
        sql: &str,
        params: &[Cell],
        each: &mut dyn FnMut(&dyn Row) -> Result<(), String>,
    ) -> Result<(), LedgerError>;
    /// Runs `work` in one transaction, committed if it succeeds (run again where the store
    /// says a failure is transient: `work` holds nothing between runs).
    fn transaction(&mut self, work: &mut dyn FnMut(&mut dyn Tx) -> Result<(), Fail>) -> Result<(), LedgerError>;
}

/// An open ledger.
pub struct Ledger {
    store: Box<dyn Store>,
    path: String,
}

impl Ledger {
    /// Opens the ledger at `path` (a file or a `postgres://` URL: [`Location`]), made if
    /// missing, migrated to [`SCHEMA_VERSION`] if older.
    pub fn open(path: &Path) -> Result<Ledger, LedgerError> {
        Self::open_at(&Location::of(path), true)
    }

    /// Opens an existing ledger to read (and migrate) it; a missing one is an error.
    pub fn open_existing(path: &Path) -> Result<Ledger, LedgerError> {
        Self::open_at(&Location::of(path), false)
    }

    pub fn open_at(at: &Location, create: bool) -> Result<Ledger, LedgerError> {
        Self::open_at_version(at, create, SCHEMA_VERSION)
    }

    /// A ledger made or migrated only to schema `version` (1 ≤ version ≤ [`SCHEMA_VERSION`]),
    /// as a launchbench of that schema made it: for the tests of the migrations, which then
    /// open it as this one does. Its rows are written by the same statements (the columns
    /// have not changed).
    #[doc(hidden)]
    pub fn open_at_version(at: &Location, create: bool, version: i64) -> Result<Ledger, LedgerError> {
        let path = at.name();
        let version = version.clamp(1, SCHEMA_VERSION);
        let store: Box<dyn Store> = match at {
            Location::Sqlite(file) => Box::new(sqlite::SqliteStore::open(file, &path, create, version)?),
            Location::Postgres(url) => Box::new(postgres::PgStore::open(url, &path, create, version)?),
        };
        Ok(Ledger { store, path })
    }

    /// The ledger's name (a file's path, a URL without its password).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The schema version of the open ledger.
    pub fn version(&self) -> Result<i64, LedgerError> {
        self.store.version()
    }

    /// Writes a session's row; a session of the same key (the same session rebuilt, or
    /// re-judged alike) is replaced with all its trials, which are then written again.
    pub fn begin_session(&mut self, s: &SessionRow) -> Result<(), LedgerError> {
        let pg = self.store.dialect() == Dialect::Postgres;
        let insert = sql::insert(&sql::SESSIONS);
        self.store.transaction(&mut |tx| {
            // Under READ COMMITTED two rewrites of one key could both delete the old row and
            // then both insert (one failing on the key): a lock on the key (a hash of it, held
            // to the commit) makes them take turns. SQLite's writers take turns already
            // (`BEGIN IMMEDIATE`).
            if pg {
                tx.execute(
                    "SELECT pg_advisory_xact_lock(hashtextextended(?1, 0))",
                    &[Cell::Text(Some(&s.key))],
                )?;
            }
            tx.execute(sql::DELETE_SESSION, &[Cell::Text(Some(&s.key))])?;
            tx.execute(&insert, &sql::session_cells(s))?;
            Ok(())
        })
    }

    /// A session's outcome and recording, once it is over.
    pub fn finish_session(
        &mut self,
        key: &str,
        outcome: &str,
        recording: Option<(&str, &str)>,
    ) -> Result<(), LedgerError> {
        let (rec, sha) = recording.unzip();
        self.store.transaction(&mut |tx| {
            tx.execute(
                sql::FINISH_SESSION,
                &[
                    Cell::Text(Some(key)),
                    Cell::Text(Some(outcome)),
                    Cell::Text(rec),
                    Cell::Text(sha),
                ],
            )
            .map(|_| ())
        })
    }

    /// One trial's rows (or a fit's parameters), in one transaction: all or none.
    pub fn add(&mut self, rows: &LedgerRows) -> Result<(), LedgerError> {
        self.add_all(std::slice::from_ref(rows))
    }

    /// Several trials' rows in one transaction (a rebuilt session's: all or none).
    ///
    /// Two benches writing at once lose nothing: each writes its own session's rows, and a
    /// row is written whole by one statement that replaces the row of its key (SQLite's
    /// `INSERT OR REPLACE`, PostgreSQL's upsert, which under READ COMMITTED inserts or updates
    /// atomically however the other commits interleave), so no transaction reads what another
    /// may change and none need see a snapshot (SERIALIZABLE would only add failures to retry).
    pub fn add_all(&mut self, all: &[LedgerRows]) -> Result<(), LedgerError> {
        let d = self.store.dialect();
        let (trials, measurements, flags, parameters) = (
            d.upsert(&sql::TRIALS),
            d.upsert(&sql::MEASUREMENTS),
            d.upsert(&sql::FLAGS),
            d.upsert(&sql::PARAMETERS),
        );
        self.store.transaction(&mut |tx| {
            for rows in all {
                for t in &rows.trials {
                    tx.execute(&trials, &sql::trial_cells(t))?;
                }
                for m in &rows.measurements {
                    tx.execute(&measurements, &sql::measurement_cells(m))?;
                }
                for f in &rows.flags {
                    tx.execute(&flags, &sql::flag_cells(f))?;
                }
                for p in &rows.parameters {
                    tx.execute(&parameters, &sql::parameter_cells(p))?;
                }
            }
            Ok(())
        })
    }

    /// Every row of `query`, mapped by `of`.
    fn read<T>(
        &self,
        query: &str,
        params: &[Cell],
        of: fn(&dyn Row) -> Result<T, String>,
    ) -> Result<Vec<T>, LedgerError> {
        let mut out = Vec::new();
        self.store.query(query, params, &mut |r| {
            out.push(of(r)?);
            Ok(())
        })?;
        Ok(out)
    }

    /// Every session, oldest first (`unit`: of that unit only).
    pub fn sessions(&self, unit: Option<&str>) -> Result<Vec<SessionRow>, LedgerError> {
        self.read(&sql::select_sessions(), &[Cell::Text(unit)], |r| sql::session_of(r))
    }

    /// Every trial, in session order then trial order; filtered by `f`. One query over the
    /// trials in their key's order, joined to the sessions read once.
    pub fn trials(&self, f: &TrialFilter) -> Result<Vec<(SharedSession, TrialRow)>, LedgerError> {
        let sessions = self.admitted(f)?;
        let rows = self.read(&sql::select_trials(), &[], |r| sql::trial_of(r))?;
        Ok(joined(rows, &sessions))
    }

    /// The sessions `f` admits, by key, each with its place in session order.
    fn admitted(&self, f: &TrialFilter) -> Result<HashMap<String, (usize, SharedSession)>, LedgerError> {
        Ok(self
            .sessions(f.unit.as_deref())?
            .into_iter()
            .filter(|s| f.admits(s))
            .enumerate()
            .map(|(i, s)| (s.key.clone(), (i, SharedSession::new(s))))
            .collect())
    }

    /// Every measurement of the sessions `f` admits, in session, trial and name order.
    pub fn measurements(&self, f: &TrialFilter) -> Result<Vec<(SharedSession, MeasurementRow)>, LedgerError> {
        let sessions = self.admitted(f)?;
        let rows = self.read(&sql::select_measurements(), &[], |r| sql::measurement_of(r))?;
        Ok(joined(rows, &sessions))
    }

    /// Capability ([`crate::ledger::analysis::capability`]) of the sessions `f` admits: the measurements read
    /// in one query, only the columns it needs, each straight into its group (no row kept).
    pub fn capability(&self, f: &TrialFilter) -> Result<Vec<CapabilityRow>, LedgerError> {
        let mut groups = CapabilityGroups::default();
        let sessions: HashMap<String, SessionOrder> = self
            .sessions(f.unit.as_deref())?
            .into_iter()
            .filter(|s| f.admits(s))
            .filter_map(|s| groups.session(&s).map(|o| (s.key, o)))
            .collect();
        self.store.query(sql::SELECT_CAPABILITY, &[], &mut |r| {
            fn need<T>(v: Option<T>, i: usize) -> Result<T, String> {
                v.ok_or_else(|| format!("column {i} is NULL"))
            }
            let Some(&session) = sessions.get(need(r.str(0)?, 0)?) else {
                return Ok(());
            };
            let condition = match (r.str(2)?, r.real(3)?, r.real(4)?) {
                (Some(label), Some(mass), Some(pressure)) => groups.condition(label, mass, pressure),
                _ => groups.condition_named(""),
            };
            let figure = Figure {
                trial: need(r.int(1)?, 1)?,
                condition,
                name: need(r.str(5)?, 5)?,
                unit: need(r.str(6)?, 6)?,
                value: need(r.real(7)?, 7)?,
                low: r.real(8)?,
                high: r.real(9)?,
                pass: need(r.bool(10)?, 10)?,
            };
            groups.push(session, &figure);
            Ok(())
        })?;
        Ok(groups.finish())
    }

    /// Every flag, in session, trial and raising order.
    pub fn flags(&self) -> Result<Vec<FlagRow>, LedgerError> {
        self.read(&sql::select_flags(), &[], |r| sql::flag_of(r))
    }

    /// Every identified parameter, oldest session first (`unit`: of that unit only).
    pub fn parameters(&self, unit: Option<&str>) -> Result<Vec<(SharedSession, ParameterRow)>, LedgerError> {
        let sessions = self.admitted(&TrialFilter {
            unit: unit.map(str::to_string),
            ..TrialFilter::default()
        })?;
        let rows = self.read(&sql::select_parameters(), &[], |r| sql::parameter_of(r))?;
        Ok(joined(rows, &sessions))
    }

    /// Whether a session of this key is in the ledger.
    pub fn has_session(&self, key: &str) -> Result<bool, LedgerError> {
        let mut found = false;
        self.store.query(sql::HAS_SESSION, &[Cell::Text(Some(key))], &mut |_| {
            found = true;
            Ok(())
        })?;
        Ok(found)
    }
}

/// Rows read in their key's order (session, then trial and the rest), each with its session,
/// those of sessions not admitted left out, in session order (start, key): a stable sort by the
/// session's place keeps each session's rows in their order. Sorting here rather than in the
/// query (a join ordered by the sessions' start) spares the database a sort of every row: a
/// million measurements' sort was a large part of an export.
fn joined<R: SessionOf>(rows: Vec<R>, sessions: &HashMap<String, (usize, SharedSession)>) -> Vec<(SharedSession, R)> {
    let mut out: Vec<(usize, SharedSession, R)> = rows
        .into_iter()
        .filter_map(|r| sessions.get(r.session()).map(|(i, s)| (*i, s.clone(), r)))
        .collect();
    out.sort_by_key(|(i, ..)| *i);
    out.into_iter().map(|(_, s, r)| (s, r)).collect()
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

impl SessionOf for ParameterRow {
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
