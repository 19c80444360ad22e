//! The ledger exported as Parquet for analysts (DuckDB, Spark, pandas): one directory per
//! table, partitioned Hive style by the UTC day of each session's start
//! (`trials/date=2026-12-23/part-0.parquet`), every row carrying its session's identity so
//! that no join is needed. Columns and units: docs/ledger.md.
//!
//! The export is whole or absent: written into a directory beside the target and renamed into
//! place (`shell::output::DirOutput`).

use super::{Ledger, LedgerError, TrialFilter};
use crate::ledger::analysis::utc_day;
use crate::ledger::{FlagRow, MeasurementRow, ParameterRow, SessionRow, SharedSession, TrialRow};
use crate::shell::output::{DirOutput, OutputError};
use arrow_array::{ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The export's own schema version (its columns), in every file's key-value metadata as
/// `schema_version`; raised when a column changes meaning or goes.
pub const EXPORT_SCHEMA_VERSION: u32 = 1;

/// The tables exported, each a directory of the export.
pub const TABLES: [&str; 5] = ["sessions", "trials", "measurements", "flags", "parameters"];

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Ledger(#[from] LedgerError),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("{path}: holds {entry}, which no export writes; an export replaces only an earlier export (give another directory)")]
    NotAnExport { path: String, entry: String },
    #[error("{path}: {message}")]
    Write { path: String, message: String },
}

/// What an export wrote: per table, its rows and their partitions.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Exported {
    pub dir: PathBuf,
    pub tables: Vec<TableExported>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TableExported {
    pub table: &'static str,
    pub rows: usize,
    /// (UTC day, rows), oldest first.
    pub partitions: Vec<(String, usize)>,
}

/// Writes the sessions `f` admits, and their trials, measurements, flags and parameters, as
/// Parquet under `dir`. An existing `dir` must be empty, or (with `replace`) an earlier export.
pub fn export(ledger: &Ledger, f: &TrialFilter, dir: &Path, replace: bool) -> Result<Exported, ExportError> {
    if replace {
        refuse_foreign(dir)?;
    }
    let out = DirOutput::stage(dir, replace)?;
    let sessions: Vec<SharedSession> = ledger
        .sessions(f.unit.as_deref())?
        .into_iter()
        .filter(|s| f.admits(s))
        .map(SharedSession::new)
        .collect();
    let by_key: HashMap<&str, &SharedSession> = sessions.iter().map(|s| (s.key.as_str(), s)).collect();
    let trials = ledger.trials(f)?;
    let measurements = ledger.measurements(f)?;
    // Flags and parameters are read whole; the filter is the sessions admitted.
    let flags: Vec<Flag> = ledger
        .flags()?
        .into_iter()
        .filter_map(|r| by_key.get(r.session.as_str()).map(|s| (SharedSession::clone(s), r)))
        .collect();
    let parameters: Vec<Parameter> = ledger
        .parameters(f.unit.as_deref())?
        .into_iter()
        .filter_map(|(_, r)| by_key.get(r.session.as_str()).map(|s| (SharedSession::clone(s), r)))
        .collect();
    let version = ledger.version()?;
    let w = Writer {
        root: out.path(),
        ledger_version: version,
    };
    let tables = vec![
        w.table("sessions", &sessions, |s| s, session_columns())?,
        w.table("trials", &trials, |(s, _)| s, trial_columns())?,
        w.table("measurements", &measurements, |(s, _)| s, measurement_columns())?,
        w.table("flags", &flags, |(s, _)| s, flag_columns())?,
        w.table("parameters", &parameters, |(s, _)| s, parameter_columns())?,
    ];
    let dir = out.commit()?;
    Ok(Exported { dir, tables })
}

/// With `--force`, only an earlier export is replaced: a directory holding anything else (a
/// home directory given by mistake) is not removed.
fn refuse_foreign(dir: &Path) -> Result<(), ExportError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    if std::fs::symlink_metadata(dir).is_ok_and(|m| m.file_type().is_symlink()) {
        return Ok(()); // refused as a link by the output layer
    }
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let is_table = TABLES.contains(&name.as_str()) && e.file_type().is_ok_and(|t| t.is_dir());
        if !is_table {
            return Err(ExportError::NotAnExport {
                path: crate::excerpt::escape(&dir.display().to_string()),
                entry: crate::excerpt::escape(&name),
            });
        }
    }
    Ok(())
}

/// One column: its name, whether it may be null, and how a row gives its value.
enum Column<R> {
    Str(&'static str, bool, Get<R, str>),
    I64(&'static str, bool, Get<R, i64>),
    F64(&'static str, bool, Get<R, f64>),
    Bool(&'static str, bool, Get<R, bool>),
}

/// A column's value of a row (a borrow for text, a copy for numbers).
type Get<R, T> = Box<dyn Fn(&R) -> Option<<T as Value>::Of<'_>>>;

trait Value {
    type Of<'a>;
}
impl Value for str {
    type Of<'a> = &'a str;
}
impl Value for i64 {
    type Of<'a> = i64;
}
impl Value for f64 {
    type Of<'a> = f64;
}
impl Value for bool {
    type Of<'a> = bool;
}

// Constructors, so that each closure's signature (a borrow of the row) is inferred from the bound.
fn text<R>(name: &'static str, f: impl Fn(&R) -> &str + 'static) -> Column<R> {
    Column::Str(name, false, Box::new(move |r| Some(f(r))))
}
fn text_or_null<R>(name: &'static str, f: impl Fn(&R) -> Option<&str> + 'static) -> Column<R> {
    Column::Str(name, true, Box::new(f))
}
fn int<R>(name: &'static str, f: impl Fn(&R) -> i64 + 'static) -> Column<R> {
    Column::I64(name, false, Box::new(move |r| Some(f(r))))
}
fn int_or_null<R>(name: &'static str, f: impl Fn(&R) -> Option<i64> + 'static) -> Column<R> {
    Column::I64(name, true, Box::new(f))
}
fn real<R>(name: &'static str, f: impl Fn(&R) -> f64 + 'static) -> Column<R> {
    Column::F64(name, false, Box::new(move |r| Some(f(r))))
}
fn real_or_null<R>(name: &'static str, f: impl Fn(&R) -> Option<f64> + 'static) -> Column<R> {
    Column::F64(name, true, Box::new(f))
}
fn boolean<R>(name: &'static str, f: impl Fn(&R) -> bool + 'static) -> Column<R> {
    Column::Bool(name, false, Box::new(move |r| Some(f(r))))
}
fn boolean_or_null<R>(name: &'static str, f: impl Fn(&R) -> Option<bool> + 'static) -> Column<R> {
    Column::Bool(name, true, Box::new(f))
}

impl<R> Column<R> {
    fn field(&self) -> Field {
        let (name, nullable, t) = match self {
            Column::Str(n, z, _) => (n, z, DataType::Utf8),
            Column::I64(n, z, _) => (n, z, DataType::Int64),
            Column::F64(n, z, _) => (n, z, DataType::Float64),
            Column::Bool(n, z, _) => (n, z, DataType::Boolean),
        };
        Field::new(*name, t, *nullable)
    }

    fn array(&self, rows: &[&R]) -> ArrayRef {
        match self {
            Column::Str(_, _, f) => Arc::new(rows.iter().map(|r| f(r)).collect::<StringArray>()),
            Column::I64(_, _, f) => Arc::new(rows.iter().map(|r| f(r)).collect::<Int64Array>()),
            Column::F64(_, _, f) => Arc::new(rows.iter().map(|r| f(r)).collect::<Float64Array>()),
            Column::Bool(_, _, f) => Arc::new(rows.iter().map(|r| f(r)).collect::<BooleanArray>()),
        }
    }
}

/// The session's identity, first in every table but `sessions` (which has it as its own).
fn identity<R: 'static>(s: fn(&R) -> &SessionRow) -> Vec<Column<R>> {
    vec![
        text("session", move |r| &s(r).key),
        text("command", move |r| &s(r).command),
        text_or_null("campaign", move |r| s(r).campaign.as_deref()),
        text_or_null("plan_sha256", move |r| s(r).plan_sha256.as_deref()),
        text_or_null("unit", move |r| s(r).unit.as_deref()),
        text_or_null("part_number", move |r| s(r).part_number.as_deref()),
        text_or_null("revision", move |r| s(r).revision.as_deref()),
        text("station", move |r| &s(r).station),
        text_or_null("operator", move |r| s(r).operator.as_deref()),
        int("session_started_ns", move |r| s(r).started_ns),
        text("session_outcome", move |r| &s(r).outcome),
    ]
}

fn session_columns() -> Vec<Column<SharedSession>> {
    vec![
        text("session", |s: &SharedSession| &s.key),
        text("command", |s: &SharedSession| &s.command),
        text_or_null("campaign", |s: &SharedSession| s.campaign.as_deref()),
        text_or_null("plan_sha256", |s: &SharedSession| s.plan_sha256.as_deref()),
        text_or_null("unit", |s: &SharedSession| s.unit.as_deref()),
        text_or_null("part_number", |s: &SharedSession| s.part_number.as_deref()),
        text_or_null("revision", |s: &SharedSession| s.revision.as_deref()),
        text("station", |s: &SharedSession| &s.station),
        text_or_null("operator", |s: &SharedSession| s.operator.as_deref()),
        int("started_ns", |s: &SharedSession| s.started_ns),
        text("outcome", |s: &SharedSession| &s.outcome),
        int_or_null("trials_planned", |s: &SharedSession| s.trials_planned),
        text("config", |s: &SharedSession| &s.config),
        text("config_sha256", |s: &SharedSession| &s.config_sha256),
        text("dbc_sha256", |s: &SharedSession| &s.dbc_sha256),
        text("software", |s: &SharedSession| &s.software),
        text_or_null("recording", |s: &SharedSession| s.recording.as_deref()),
        text_or_null("recording_sha256", |s: &SharedSession| s.recording_sha256.as_deref()),
    ]
}

type Trial = (SharedSession, TrialRow);

fn trial_columns() -> Vec<Column<Trial>> {
    let mut c = identity::<Trial>(|r| &r.0);
    c.extend([
        int("trial", |r: &Trial| r.1.idx),
        text("label", |r: &Trial| &r.1.label),
        real("uav_mass_kg", |r: &Trial| r.1.uav_mass_kg),
        real("inflation_pressure_pa", |r: &Trial| r.1.inflation_pressure_pa),
        boolean("fired", |r: &Trial| r.1.fired),
        boolean_or_null("pass", |r: &Trial| r.1.pass),
        text_or_null("verdict", |r: &Trial| r.1.verdict.as_deref()),
        text_or_null("not_judged", |r: &Trial| r.1.not_judged.as_deref()),
        int_or_null("release_ns", |r: &Trial| r.1.release_ns),
        real_or_null("launch_velocity_mps", |r: &Trial| r.1.launch_velocity_mps),
        real_or_null("launch_velocity_u_mps", |r: &Trial| r.1.launch_velocity_u_mps),
        real_or_null("twin_launch_velocity_mps", |r: &Trial| r.1.twin_launch_velocity_mps),
        real_or_null("max_overload_g", |r: &Trial| r.1.max_overload_g),
        real_or_null("max_overload_u_g", |r: &Trial| r.1.max_overload_u_g),
        real_or_null("launch_time_s", |r: &Trial| r.1.launch_time_s),
        real_or_null("launch_time_u_s", |r: &Trial| r.1.launch_time_u_s),
        text_or_null("cause", |r: &Trial| r.1.cause.as_deref()),
    ]);
    c
}

type Measurement = (SharedSession, MeasurementRow);

fn measurement_columns() -> Vec<Column<Measurement>> {
    let mut c = identity::<Measurement>(|r| &r.0);
    c.extend([
        int("trial", |r: &Measurement| r.1.trial),
        text("name", |r: &Measurement| &r.1.name),
        real("value", |r: &Measurement| r.1.value),
        real_or_null("uncertainty", |r: &Measurement| r.1.uncertainty),
        // The ledger's `unit` of a measurement is its physical unit; here `unit` is the unit
        // under test, as in every table of the export.
        text("value_unit", |r: &Measurement| &r.1.unit),
        real_or_null("low", |r: &Measurement| r.1.low),
        real_or_null("high", |r: &Measurement| r.1.high),
        boolean("pass", |r: &Measurement| r.1.pass),
    ]);
    c
}

type Flag = (SharedSession, FlagRow);

fn flag_columns() -> Vec<Column<Flag>> {
    let mut c = identity::<Flag>(|r| &r.0);
    c.extend([
        int("trial", |r: &Flag| r.1.trial),
        int("seq", |r: &Flag| r.1.seq),
        text("kind", |r: &Flag| &r.1.kind),
        int("t_ns", |r: &Flag| r.1.t_ns),
        real("since_release_s", |r: &Flag| r.1.since_release_s),
        text("cause", |r: &Flag| &r.1.cause),
        real_or_null("statistic", |r: &Flag| r.1.statistic),
        real_or_null("threshold", |r: &Flag| r.1.threshold),
        text("detail", |r: &Flag| &r.1.detail),
    ]);
    c
}

type Parameter = (SharedSession, ParameterRow);

fn parameter_columns() -> Vec<Column<Parameter>> {
    let mut c = identity::<Parameter>(|r| &r.0);
    c.extend([
        text("key", |r: &Parameter| &r.1.key),
        real("value", |r: &Parameter| r.1.value),
        real("std_error", |r: &Parameter| r.1.std_error),
        text("si_unit", |r: &Parameter| &r.1.si_unit),
    ]);
    c
}

/// Writes tables under the temporary directory.
struct Writer<'a> {
    root: &'a Path,
    ledger_version: i64,
}

impl Writer<'_> {
    /// One table: its rows grouped by their session's UTC day, one file per day. A table with
    /// no rows has no directory (there is no day to put it under).
    fn table<R>(
        &self,
        table: &'static str,
        rows: &[R],
        session: impl Fn(&R) -> &SessionRow,
        columns: Vec<Column<R>>,
    ) -> Result<TableExported, ExportError> {
        let schema = Arc::new(Schema::new(columns.iter().map(Column::field).collect::<Vec<_>>()));
        // The rows come in session start order, so the days do too; a map keeps them sorted
        // whatever the order.
        let mut days: BTreeMap<String, Vec<&R>> = BTreeMap::new();
        // A session's rows come together: its day is written out once, not once per row.
        let mut last: Option<(i64, String)> = None;
        for r in rows {
            let t = session(r).started_ns;
            let day = match last.take() {
                Some((at, day)) if at == t => day,
                _ => utc_day(t),
            };
            match days.get_mut(day.as_str()) {
                Some(part) => part.push(r),
                None => {
                    days.insert(day.clone(), vec![r]);
                }
            }
            last = Some((t, day));
        }
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .set_key_value_metadata(Some(vec![
                KeyValue::new("schema_version".into(), EXPORT_SCHEMA_VERSION.to_string()),
                KeyValue::new("table".into(), table.to_string()),
                KeyValue::new("ledger_schema_version".into(), self.ledger_version.to_string()),
                KeyValue::new("software".into(), format!("launchbench {}", env!("CARGO_PKG_VERSION"))),
            ]))
            .build();
        let mut partitions = Vec::new();
        for (day, part) in &days {
            let dir = self.root.join(table).join(format!("date={day}"));
            std::fs::create_dir_all(&dir).map_err(|e| write_error(&dir, e))?;
            let path = dir.join("part-0.parquet");
            let arrays: Vec<ArrayRef> = columns.iter().map(|c| c.array(part)).collect();
            let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(|e| write_error(&path, e))?;
            let file = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
                .map_err(|e| write_error(&path, e))?;
            let mut w = parquet::arrow::ArrowWriter::try_new(
                std::io::BufWriter::new(file),
                schema.clone(),
                Some(props.clone()),
            )
            .map_err(|e| write_error(&path, e))?;
            w.write(&batch).map_err(|e| write_error(&path, e))?;
            // Flushed and closed; made durable with the rest before the rename that publishes
            // the export (`DirOutput::commit`), not one file at a time.
            w.into_inner()
                .map_err(|e| write_error(&path, e))?
                .into_inner()
                .map_err(|e| write_error(&path, e.into_error()))?;
            partitions.push((day.clone(), part.len()));
        }
        Ok(TableExported {
            table,
            rows: rows.len(),
            partitions,
        })
    }
}

fn write_error(path: &Path, e: impl std::fmt::Display) -> ExportError {
    ExportError::Write {
        path: crate::excerpt::escape(&path.display().to_string()),
        message: crate::excerpt::escape(&e.to_string()),
    }
}
