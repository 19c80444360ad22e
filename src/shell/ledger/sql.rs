//! What SQLite and PostgreSQL share: the schema, written once with its column types as
//! placeholders each dialect fills; the tables' columns, from which both dialects' inserts and
//! selects are made; and the mapping of each row to its parameters and back, through a cell
//! type of four kinds (text, integer, float, boolean) both drivers can bind and read.

use crate::ledger::{FlagRow, MeasurementRow, ParameterRow, SessionRow, TrialRow};

/// The two dialects. Where they differ:
/// - integers: SQLite's `INTEGER` is 64-bit, PostgreSQL's is 32: `BIGINT` there (nanoseconds
///   since 1970 need 64 bits);
/// - floats: SQLite's `REAL` is a double, PostgreSQL's a single: `DOUBLE PRECISION` there;
/// - booleans: SQLite has none (0 and 1 in an `INTEGER`), PostgreSQL's `BOOLEAN`;
/// - parameters: `?1` in SQLite, `$1` in PostgreSQL (the SQL here is written with `?N`);
/// - replacing a row: `INSERT OR REPLACE` in SQLite, `INSERT … ON CONFLICT (key) DO UPDATE`
///   in PostgreSQL (a row-level upsert, atomic under READ COMMITTED);
/// - the schema version: `PRAGMA user_version` in SQLite; PostgreSQL has none, so a one-row
///   table `launchbench_schema` (made by the first migration).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Dialect {
    Sqlite,
    Postgres,
}

impl Dialect {
    /// `sql` with this dialect's types in place of `{i64}`, `{f64}` and `{bool}` (the SQLite
    /// text is the one the ledger's first schema was written with).
    pub(super) fn types(self, sql: &str) -> String {
        let (i, f, b) = match self {
            Dialect::Sqlite => ("INTEGER", "REAL", "INTEGER"),
            Dialect::Postgres => ("BIGINT", "DOUBLE PRECISION", "BOOLEAN"),
        };
        sql.replace("{i64}", i).replace("{f64}", f).replace("{bool}", b)
    }

    /// `sql` (parameters `?N`) in this dialect: the SQL here has no `?` but its parameters.
    pub(super) fn params(self, sql: &str) -> String {
        match self {
            Dialect::Sqlite => sql.to_string(),
            Dialect::Postgres => sql.replace('?', "$"),
        }
    }

    /// The statement that writes a row of `t`, replacing the row of the same key (parameters
    /// `?N`, as all the SQL here: the store puts it in its dialect).
    pub(super) fn upsert(self, t: &Table) -> String {
        match self {
            Dialect::Sqlite => insert(t).replacen("INSERT", "INSERT OR REPLACE", 1),
            Dialect::Postgres => {
                let set: Vec<String> = t
                    .cols
                    .iter()
                    .filter(|c| !t.key.contains(c))
                    .map(|c| format!("{c} = EXCLUDED.{c}"))
                    .collect();
                format!(
                    "{} ON CONFLICT ({}) DO UPDATE SET {}",
                    insert(t),
                    t.key.join(", "),
                    set.join(", ")
                )
            }
        }
    }
}

/// The statement that writes a row of `t` (parameters `?N`).
pub(super) fn insert(t: &Table) -> String {
    let values: Vec<String> = (1..=t.cols.len()).map(|i| format!("?{i}")).collect();
    format!(
        "INSERT INTO {} ({}) VALUES ({})",
        t.name,
        t.cols.join(", "),
        values.join(", ")
    )
}

/// A step of the schema: the same text in both dialects, or each its own (types as in
/// [`Dialect::types`] either way).
pub(super) enum Migration {
    Both(&'static str),
    Each {
        sqlite: &'static str,
        postgres: &'static str,
    },
}

impl Migration {
    /// The step's SQL in `d`.
    pub(super) fn sql(&self, d: Dialect) -> String {
        match (self, d) {
            (Migration::Both(sql), _) => d.types(sql),
            (Migration::Each { sqlite, .. }, Dialect::Sqlite) => d.types(sqlite),
            (Migration::Each { postgres, .. }, Dialect::Postgres) => d.types(postgres),
        }
    }
}

/// Migration `i` takes a ledger from version `i` to `i + 1`; a new ledger runs them all.
pub(super) const MIGRATIONS: [Migration; 2] = [
    Migration::Both(SCHEMA_V1),
    Migration::Each {
        sqlite: SQLITE_V2,
        postgres: POSTGRES_V2,
    },
];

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
    started_ns {i64} NOT NULL,
    outcome TEXT NOT NULL,
    trials_planned {i64},
    recording TEXT,
    recording_sha256 TEXT
);
CREATE INDEX sessions_unit ON sessions(unit, started_ns);
CREATE TABLE trials (
    session TEXT NOT NULL REFERENCES sessions(key) ON DELETE CASCADE,
    idx {i64} NOT NULL,
    unit TEXT,
    label TEXT NOT NULL,
    uav_mass_kg {f64} NOT NULL,
    inflation_pressure_pa {f64} NOT NULL,
    fired {bool} NOT NULL,
    pass {bool},
    verdict TEXT,
    not_judged TEXT,
    release_ns {i64},
    launch_velocity_mps {f64},
    launch_velocity_u_mps {f64},
    twin_launch_velocity_mps {f64},
    max_overload_g {f64},
    max_overload_u_g {f64},
    launch_time_s {f64},
    launch_time_u_s {f64},
    cause TEXT,
    PRIMARY KEY (session, idx)
);
CREATE INDEX trials_unit ON trials(unit);
CREATE TABLE measurements (
    session TEXT NOT NULL,
    trial {i64} NOT NULL,
    name TEXT NOT NULL,
    value {f64} NOT NULL,
    uncertainty {f64},
    unit TEXT NOT NULL,
    low {f64},
    high {f64},
    pass {bool} NOT NULL,
    PRIMARY KEY (session, trial, name),
    FOREIGN KEY (session, trial) REFERENCES trials(session, idx) ON DELETE CASCADE
);
CREATE INDEX measurements_name ON measurements(name);
CREATE TABLE flags (
    session TEXT NOT NULL,
    trial {i64} NOT NULL,
    seq {i64} NOT NULL,
    kind TEXT NOT NULL,
    t_ns {i64} NOT NULL,
    since_release_s {f64} NOT NULL,
    cause TEXT NOT NULL,
    statistic {f64},
    threshold {f64},
    detail TEXT NOT NULL,
    PRIMARY KEY (session, trial, seq),
    FOREIGN KEY (session, trial) REFERENCES trials(session, idx) ON DELETE CASCADE
);
CREATE TABLE parameters (
    session TEXT NOT NULL REFERENCES sessions(key) ON DELETE CASCADE,
    unit TEXT,
    key TEXT NOT NULL,
    value {f64} NOT NULL,
    std_error {f64} NOT NULL,
    si_unit TEXT NOT NULL,
    PRIMARY KEY (session, key)
);
";

/// Version 2, for a trial's transaction to write fewer pages (each page a trial changes is
/// written whole to SQLite's WAL at its commit): the two indexes no query used (`trials_unit`,
/// `measurements_name`: every read scans in key order and filters by session) dropped, and in
/// SQLite the tables of trials, measurements, flags and parameters kept in their key's order
/// (`WITHOUT ROWID`: one B-tree each, where a rowid table with a key is two). SQLite cannot
/// alter a table so: each is made again, its rows copied (the migration runs with foreign keys
/// off, as SQLite's documentation says a table must be rebuilt, and checks them before its
/// commit). PostgreSQL keeps its tables (heaps with a key index, which it has no other form
/// of), its two indexes dropped.
const SQLITE_V2: &str = "
DROP INDEX trials_unit;
DROP INDEX measurements_name;
CREATE TABLE trials_v2 (
    session TEXT NOT NULL REFERENCES sessions(key) ON DELETE CASCADE,
    idx {i64} NOT NULL,
    unit TEXT,
    label TEXT NOT NULL,
    uav_mass_kg {f64} NOT NULL,
    inflation_pressure_pa {f64} NOT NULL,
    fired {bool} NOT NULL,
    pass {bool},
    verdict TEXT,
    not_judged TEXT,
    release_ns {i64},
    launch_velocity_mps {f64},
    launch_velocity_u_mps {f64},
    twin_launch_velocity_mps {f64},
    max_overload_g {f64},
    max_overload_u_g {f64},
    launch_time_s {f64},
    launch_time_u_s {f64},
    cause TEXT,
    PRIMARY KEY (session, idx)
) WITHOUT ROWID;
INSERT INTO trials_v2 SELECT * FROM trials;
DROP TABLE trials;
ALTER TABLE trials_v2 RENAME TO trials;
CREATE TABLE measurements_v2 (
    session TEXT NOT NULL,
    trial {i64} NOT NULL,
    name TEXT NOT NULL,
    value {f64} NOT NULL,
    uncertainty {f64},
    unit TEXT NOT NULL,
    low {f64},
    high {f64},
    pass {bool} NOT NULL,
    PRIMARY KEY (session, trial, name),
    FOREIGN KEY (session, trial) REFERENCES trials(session, idx) ON DELETE CASCADE
) WITHOUT ROWID;
INSERT INTO measurements_v2 SELECT * FROM measurements;
DROP TABLE measurements;
ALTER TABLE measurements_v2 RENAME TO measurements;
CREATE TABLE flags_v2 (
    session TEXT NOT NULL,
    trial {i64} NOT NULL,
    seq {i64} NOT NULL,
    kind TEXT NOT NULL,
    t_ns {i64} NOT NULL,
    since_release_s {f64} NOT NULL,
    cause TEXT NOT NULL,
    statistic {f64},
    threshold {f64},
    detail TEXT NOT NULL,
    PRIMARY KEY (session, trial, seq),
    FOREIGN KEY (session, trial) REFERENCES trials(session, idx) ON DELETE CASCADE
) WITHOUT ROWID;
INSERT INTO flags_v2 SELECT * FROM flags;
DROP TABLE flags;
ALTER TABLE flags_v2 RENAME TO flags;
CREATE TABLE parameters_v2 (
    session TEXT NOT NULL REFERENCES sessions(key) ON DELETE CASCADE,
    unit TEXT,
    key TEXT NOT NULL,
    value {f64} NOT NULL,
    std_error {f64} NOT NULL,
    si_unit TEXT NOT NULL,
    PRIMARY KEY (session, key)
) WITHOUT ROWID;
INSERT INTO parameters_v2 SELECT * FROM parameters;
DROP TABLE parameters;
ALTER TABLE parameters_v2 RENAME TO parameters;
";

const POSTGRES_V2: &str = "
DROP INDEX trials_unit;
DROP INDEX measurements_name;
";

/// A table's columns in the order its row's fields are bound and read, and its key.
pub(super) struct Table {
    pub name: &'static str,
    pub cols: &'static [&'static str],
    pub key: &'static [&'static str],
}

impl Table {
    /// The columns, each prefixed with `alias.`, for a select.
    pub(super) fn select(&self, alias: &str) -> String {
        let cols: Vec<String> = self.cols.iter().map(|c| format!("{alias}.{c}")).collect();
        cols.join(", ")
    }
}

pub(super) const SESSIONS: Table = Table {
    name: "sessions",
    cols: &[
        "key",
        "command",
        "campaign",
        "plan_sha256",
        "config",
        "config_sha256",
        "dbc_sha256",
        "software",
        "unit",
        "part_number",
        "revision",
        "station",
        "operator",
        "started_ns",
        "outcome",
        "trials_planned",
        "recording",
        "recording_sha256",
    ],
    key: &["key"],
};

pub(super) const TRIALS: Table = Table {
    name: "trials",
    cols: &[
        "session",
        "idx",
        "unit",
        "label",
        "uav_mass_kg",
        "inflation_pressure_pa",
        "fired",
        "pass",
        "verdict",
        "not_judged",
        "release_ns",
        "launch_velocity_mps",
        "launch_velocity_u_mps",
        "twin_launch_velocity_mps",
        "max_overload_g",
        "max_overload_u_g",
        "launch_time_s",
        "launch_time_u_s",
        "cause",
    ],
    key: &["session", "idx"],
};

pub(super) const MEASUREMENTS: Table = Table {
    name: "measurements",
    cols: &[
        "session",
        "trial",
        "name",
        "value",
        "uncertainty",
        "unit",
        "low",
        "high",
        "pass",
    ],
    key: &["session", "trial", "name"],
};

pub(super) const FLAGS: Table = Table {
    name: "flags",
    cols: &[
        "session",
        "trial",
        "seq",
        "kind",
        "t_ns",
        "since_release_s",
        "cause",
        "statistic",
        "threshold",
        "detail",
    ],
    key: &["session", "trial", "seq"],
};

pub(super) const PARAMETERS: Table = Table {
    name: "parameters",
    cols: &["session", "unit", "key", "value", "std_error", "si_unit"],
    key: &["session", "key"],
};

/// The queries, parameters `?N` (the same text in both dialects but for those).
pub(super) fn select_sessions() -> String {
    format!(
        "SELECT {} FROM sessions s WHERE CAST(?1 AS TEXT) IS NULL OR s.unit = ?1 ORDER BY s.started_ns, s.key",
        SESSIONS.select("s")
    )
}

/// Every trial in its key's order (the caller puts the sessions in theirs).
pub(super) fn select_trials() -> String {
    format!("SELECT {} FROM trials t ORDER BY t.session, t.idx", TRIALS.select("t"))
}

/// Every measurement in its key's order (the caller puts the sessions in theirs).
pub(super) fn select_measurements() -> String {
    format!(
        "SELECT {} FROM measurements m ORDER BY m.session, m.trial, m.name",
        MEASUREMENTS.select("m")
    )
}

pub(super) fn select_flags() -> String {
    format!(
        "SELECT {} FROM flags f JOIN sessions s ON s.key = f.session ORDER BY s.started_ns, f.session, f.trial, f.seq",
        FLAGS.select("f")
    )
}

/// Every parameter in its key's order (the caller puts the sessions in theirs).
pub(super) fn select_parameters() -> String {
    format!(
        "SELECT {} FROM parameters p ORDER BY p.session, p.key",
        PARAMETERS.select("p")
    )
}

/// What capability reads of each measurement: its trial's condition (label and inputs; NULL
/// for a measurement of no trial) and the figure against its limits, in no order (the groups
/// order their points themselves).
pub(super) const SELECT_CAPABILITY: &str = "SELECT m.session, m.trial, t.label, t.uav_mass_kg, \
     t.inflation_pressure_pa, m.name, m.unit, m.value, m.low, m.high, m.pass FROM measurements m \
     LEFT JOIN trials t ON t.session = m.session AND t.idx = m.trial";

pub(super) const DELETE_SESSION: &str = "DELETE FROM sessions WHERE key = ?1";
pub(super) const FINISH_SESSION: &str = "UPDATE sessions SET outcome = ?2, recording = coalesce(?3, recording), \
     recording_sha256 = coalesce(?4, recording_sha256) WHERE key = ?1";
pub(super) const HAS_SESSION: &str = "SELECT 1 FROM sessions WHERE key = ?1";

/// A value bound to a statement or read from a row: the four kinds the schema uses.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Cell<'a> {
    Text(Option<&'a str>),
    Int(Option<i64>),
    Real(Option<f64>),
    Bool(Option<bool>),
}

impl<'a> From<&'a String> for Cell<'a> {
    fn from(v: &'a String) -> Self {
        Cell::Text(Some(v))
    }
}
impl<'a> From<&'a Option<String>> for Cell<'a> {
    fn from(v: &'a Option<String>) -> Self {
        Cell::Text(v.as_deref())
    }
}
impl From<i64> for Cell<'_> {
    fn from(v: i64) -> Self {
        Cell::Int(Some(v))
    }
}
impl From<Option<i64>> for Cell<'_> {
    fn from(v: Option<i64>) -> Self {
        Cell::Int(v)
    }
}
impl From<f64> for Cell<'_> {
    fn from(v: f64) -> Self {
        Cell::Real(Some(v))
    }
}
impl From<Option<f64>> for Cell<'_> {
    fn from(v: Option<f64>) -> Self {
        Cell::Real(v)
    }
}
impl From<bool> for Cell<'_> {
    fn from(v: bool) -> Self {
        Cell::Bool(Some(v))
    }
}
impl From<Option<bool>> for Cell<'_> {
    fn from(v: Option<bool>) -> Self {
        Cell::Bool(v)
    }
}

macro_rules! cells {
    ($($e:expr),* $(,)?) => { vec![$(Cell::from($e)),*] };
}

pub(super) fn session_cells(s: &SessionRow) -> Vec<Cell<'_>> {
    cells![
        &s.key,
        &s.command,
        &s.campaign,
        &s.plan_sha256,
        &s.config,
        &s.config_sha256,
        &s.dbc_sha256,
        &s.software,
        &s.unit,
        &s.part_number,
        &s.revision,
        &s.station,
        &s.operator,
        s.started_ns,
        &s.outcome,
        s.trials_planned,
        &s.recording,
        &s.recording_sha256,
    ]
}

pub(super) fn trial_cells(t: &TrialRow) -> Vec<Cell<'_>> {
    cells![
        &t.session,
        t.idx,
        &t.unit,
        &t.label,
        t.uav_mass_kg,
        t.inflation_pressure_pa,
        t.fired,
        t.pass,
        &t.verdict,
        &t.not_judged,
        t.release_ns,
        t.launch_velocity_mps,
        t.launch_velocity_u_mps,
        t.twin_launch_velocity_mps,
        t.max_overload_g,
        t.max_overload_u_g,
        t.launch_time_s,
        t.launch_time_u_s,
        &t.cause,
    ]
}

pub(super) fn measurement_cells(m: &MeasurementRow) -> Vec<Cell<'_>> {
    cells![
        &m.session,
        m.trial,
        &m.name,
        m.value,
        m.uncertainty,
        &m.unit,
        m.low,
        m.high,
        m.pass
    ]
}

pub(super) fn flag_cells(f: &FlagRow) -> Vec<Cell<'_>> {
    cells![
        &f.session,
        f.trial,
        f.seq,
        &f.kind,
        f.t_ns,
        f.since_release_s,
        &f.cause,
        f.statistic,
        f.threshold,
        &f.detail,
    ]
}

pub(super) fn parameter_cells(p: &ParameterRow) -> Vec<Cell<'_>> {
    cells![&p.session, &p.unit, &p.key, p.value, p.std_error, &p.si_unit]
}

/// A row read, column by column in order (each driver's row behind it).
pub(super) trait Row {
    fn text(&self, i: usize) -> Result<Option<String>, String>;
    /// A text column borrowed from the row (no allocation: for reads of many rows).
    fn str(&self, i: usize) -> Result<Option<&str>, String>;
    fn int(&self, i: usize) -> Result<Option<i64>, String>;
    fn real(&self, i: usize) -> Result<Option<f64>, String>;
    fn bool(&self, i: usize) -> Result<Option<bool>, String>;
}

/// Reads a [`Row`]'s columns one after the other.
struct Cols<'r, R: Row + ?Sized> {
    row: &'r R,
    next: usize,
}

impl<R: Row + ?Sized> Cols<'_, R> {
    fn at(&mut self) -> usize {
        self.next += 1;
        self.next - 1
    }
    fn need<T>(&self, v: Option<T>) -> Result<T, String> {
        v.ok_or_else(|| format!("column {} is NULL", self.next - 1))
    }
    fn os(&mut self) -> Result<Option<String>, String> {
        let i = self.at();
        self.row.text(i)
    }
    fn s(&mut self) -> Result<String, String> {
        let v = self.os()?;
        self.need(v)
    }
    fn oi(&mut self) -> Result<Option<i64>, String> {
        let i = self.at();
        self.row.int(i)
    }
    fn i(&mut self) -> Result<i64, String> {
        let v = self.oi()?;
        self.need(v)
    }
    fn of(&mut self) -> Result<Option<f64>, String> {
        let i = self.at();
        self.row.real(i)
    }
    fn f(&mut self) -> Result<f64, String> {
        let v = self.of()?;
        self.need(v)
    }
    fn ob(&mut self) -> Result<Option<bool>, String> {
        let i = self.at();
        self.row.bool(i)
    }
    fn b(&mut self) -> Result<bool, String> {
        let v = self.ob()?;
        self.need(v)
    }
}

// Struct fields are evaluated in the order written: the columns' order.
pub(super) fn session_of(row: &(impl Row + ?Sized)) -> Result<SessionRow, String> {
    let mut c = Cols { row, next: 0 };
    Ok(SessionRow {
        key: c.s()?,
        command: c.s()?,
        campaign: c.os()?,
        plan_sha256: c.os()?,
        config: c.s()?,
        config_sha256: c.s()?,
        dbc_sha256: c.s()?,
        software: c.s()?,
        unit: c.os()?,
        part_number: c.os()?,
        revision: c.os()?,
        station: c.s()?,
        operator: c.os()?,
        started_ns: c.i()?,
        outcome: c.s()?,
        trials_planned: c.oi()?,
        recording: c.os()?,
        recording_sha256: c.os()?,
    })
}

pub(super) fn trial_of(row: &(impl Row + ?Sized)) -> Result<TrialRow, String> {
    let mut c = Cols { row, next: 0 };
    Ok(TrialRow {
        session: c.s()?,
        idx: c.i()?,
        unit: c.os()?,
        label: c.s()?,
        uav_mass_kg: c.f()?,
        inflation_pressure_pa: c.f()?,
        fired: c.b()?,
        pass: c.ob()?,
        verdict: c.os()?,
        not_judged: c.os()?,
        release_ns: c.oi()?,
        launch_velocity_mps: c.of()?,
        launch_velocity_u_mps: c.of()?,
        twin_launch_velocity_mps: c.of()?,
        max_overload_g: c.of()?,
        max_overload_u_g: c.of()?,
        launch_time_s: c.of()?,
        launch_time_u_s: c.of()?,
        cause: c.os()?,
    })
}

pub(super) fn measurement_of(row: &(impl Row + ?Sized)) -> Result<MeasurementRow, String> {
    let mut c = Cols { row, next: 0 };
    Ok(MeasurementRow {
        session: c.s()?,
        trial: c.i()?,
        name: c.s()?,
        value: c.f()?,
        uncertainty: c.of()?,
        unit: c.s()?,
        low: c.of()?,
        high: c.of()?,
        pass: c.b()?,
    })
}

pub(super) fn flag_of(row: &(impl Row + ?Sized)) -> Result<FlagRow, String> {
    let mut c = Cols { row, next: 0 };
    Ok(FlagRow {
        session: c.s()?,
        trial: c.i()?,
        seq: c.i()?,
        kind: c.s()?,
        t_ns: c.i()?,
        since_release_s: c.f()?,
        cause: c.s()?,
        statistic: c.of()?,
        threshold: c.of()?,
        detail: c.s()?,
    })
}

pub(super) fn parameter_of(row: &(impl Row + ?Sized)) -> Result<ParameterRow, String> {
    let mut c = Cols { row, next: 0 };
    Ok(ParameterRow {
        session: c.s()?,
        unit: c.os()?,
        key: c.s()?,
        value: c.f()?,
        std_error: c.f()?,
        si_unit: c.s()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dialects_differ_where_said() {
        let pg = Dialect::Postgres.params(&Dialect::Postgres.upsert(&PARAMETERS));
        assert_eq!(
            pg,
            "INSERT INTO parameters (session, unit, key, value, std_error, si_unit) VALUES ($1, $2, $3, $4, $5, $6) \
             ON CONFLICT (session, key) DO UPDATE SET unit = EXCLUDED.unit, value = EXCLUDED.value, \
             std_error = EXCLUDED.std_error, si_unit = EXCLUDED.si_unit"
        );
        assert!(Dialect::Sqlite
            .upsert(&PARAMETERS)
            .starts_with("INSERT OR REPLACE INTO parameters"));
        let pg = Dialect::Postgres.types(SCHEMA_V1);
        assert!(pg.contains("started_ns BIGINT NOT NULL") && pg.contains("fired BOOLEAN NOT NULL"));
        assert!(!pg.contains('{') && !pg.contains(" REAL"));
        let lite = Dialect::Sqlite.types(SCHEMA_V1);
        assert!(lite.contains("started_ns INTEGER NOT NULL") && lite.contains("uav_mass_kg REAL NOT NULL"));
        assert_eq!(Dialect::Postgres.params(FINISH_SESSION).matches('$').count(), 4);
    }
}
