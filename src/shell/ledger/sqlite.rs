//! The ledger in an SQLite file: WAL, writers taking turns (`BEGIN IMMEDIATE`, each waiting up
//! to [`BUSY_TIMEOUT`] for another's transaction), the schema version in `PRAGMA user_version`.

use super::sql::{Cell, Dialect, Row, MIGRATIONS};
use super::{Fail, LedgerError, Store, Tx, SCHEMA_VERSION};
use rusqlite::types::ToSqlOutput;
use rusqlite::{Connection, TransactionBehavior};
use std::path::Path;
use std::time::Duration;

/// How long a writer waits for another's transaction (two benches on one ledger).
const BUSY_TIMEOUT: Duration = Duration::from_secs(30);

pub(super) struct SqliteStore {
    conn: Connection,
    path: String,
}

impl SqliteStore {
    /// Opens (or with `create` makes) the ledger in `file`, its schema migrated to `target`
    /// ([`SCHEMA_VERSION`] but in tests of the migrations).
    pub(super) fn open(file: &Path, name: &str, create: bool, target: i64) -> Result<SqliteStore, LedgerError> {
        let e = |err: rusqlite::Error| LedgerError::Db {
            path: name.to_string(),
            message: message(&err),
        };
        if !create && !file.exists() {
            return Err(LedgerError::Missing { path: name.to_string() });
        }
        if let Ok(meta) = std::fs::symlink_metadata(file) {
            if !meta.file_type().is_file() {
                return Err(LedgerError::Db {
                    path: name.to_string(),
                    message: "not a regular file".into(),
                });
            }
        }
        use rusqlite::OpenFlags as F;
        let flags = F::SQLITE_OPEN_READ_WRITE
            | F::SQLITE_OPEN_NO_MUTEX
            | F::SQLITE_OPEN_NOFOLLOW
            | if create { F::SQLITE_OPEN_CREATE } else { F::empty() };
        let conn = Connection::open_with_flags(file, flags).map_err(e)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(e)?;
        let mut store = SqliteStore {
            conn,
            path: name.to_string(),
        };
        store.prepare(target)?;
        Ok(store)
    }

    fn err(&self, err: rusqlite::Error) -> LedgerError {
        LedgerError::Db {
            path: self.path.clone(),
            message: message(&err),
        }
    }

    /// WAL (readers never block the writer, a crash loses at most the open transaction),
    /// foreign keys, and the schema brought to `target`.
    fn prepare(&mut self, target: i64) -> Result<(), LedgerError> {
        // Reading the version first also tells an SQLite file from any other.
        let found = self.version()?;
        if found > SCHEMA_VERSION {
            return Err(LedgerError::Newer {
                path: self.path.clone(),
                found,
            });
        }
        self.conn
            .query_row("PRAGMA journal_mode = WAL", [], |_| Ok(()))
            .map_err(|e| self.err(e))?;
        // In WAL, NORMAL syncs at checkpoints, not at every commit: a crash of the process
        // loses nothing committed, a power cut may lose the last trials (their recording holds
        // them: `ledger rebuild`), and a trial's commit costs no fsync (1 700 trials/s with
        // FULL on this machine's disk, benches/ledger.rs).
        self.conn
            .execute_batch("PRAGMA synchronous = NORMAL")
            .map_err(|e| self.err(e))?;
        // A checkpoint (the WAL's pages copied back, both files synced) every 10 000 pages,
        // not SQLite's 1 000: a trial rewrites the same few B-tree pages, which a checkpoint
        // copies once however often they changed since the last, and each costs two fsyncs.
        // The WAL grows to some 40 MB between them.
        self.conn
            .execute_batch("PRAGMA wal_autocheckpoint = 10000")
            .map_err(|e| self.err(e))?;
        if found < target {
            self.migrate(target)?;
        }
        self.conn
            .execute_batch("PRAGMA foreign_keys = ON")
            .map_err(|e| self.err(e))
    }

    /// The schema brought from its version to `target` in one transaction, foreign
    /// keys off (a migration that makes a table again drops the old one, which with them on
    /// would delete its children; SQLite ignores the setting inside a transaction, so it is
    /// set before) and checked before the commit.
    fn migrate(&mut self, target: i64) -> Result<(), LedgerError> {
        self.conn
            .execute_batch("PRAGMA foreign_keys = OFF")
            .map_err(|e| self.err(e))?;
        let path = self.path.clone();
        let e = |err: rusqlite::Error| LedgerError::Db {
            path: path.clone(),
            message: message(&err),
        };
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(e)?;
        // Another writer may have migrated it meanwhile.
        let now: i64 = tx.query_row("PRAGMA user_version", [], |r| r.get(0)).map_err(e)?;
        if now > SCHEMA_VERSION {
            return Err(LedgerError::Newer { path, found: now });
        }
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
        for (v, sql) in MIGRATIONS.iter().enumerate().take(target as usize).skip(now as usize) {
            tx.execute_batch(&sql.sql(Dialect::Sqlite)).map_err(e)?;
            tx.execute_batch(&format!("PRAGMA user_version = {}", v + 1))
                .map_err(e)?;
        }
        let orphans: i64 = tx
            .query_row("SELECT count(*) FROM pragma_foreign_key_check", [], |r| r.get(0))
            .map_err(e)?;
        if orphans > 0 {
            return Err(LedgerError::Db {
                path,
                message: format!("{orphans} rows name a session or trial that is not there: not migrated"),
            });
        }
        tx.commit().map_err(e)
    }
}

impl Store for SqliteStore {
    fn dialect(&self) -> Dialect {
        Dialect::Sqlite
    }

    fn version(&self) -> Result<i64, LedgerError> {
        self.conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .map_err(|e| self.err(e))
    }

    fn query(
        &self,
        sql: &str,
        params: &[Cell],
        each: &mut dyn FnMut(&dyn Row) -> Result<(), String>,
    ) -> Result<(), LedgerError> {
        let mut st = self.conn.prepare_cached(sql).map_err(|e| self.err(e))?;
        let mut rows = st.query(rusqlite::params_from_iter(params)).map_err(|e| self.err(e))?;
        while let Some(r) = rows.next().map_err(|e| self.err(e))? {
            each(r).map_err(|message| LedgerError::Db {
                path: self.path.clone(),
                message,
            })?;
        }
        Ok(())
    }

    fn transaction(&mut self, work: &mut dyn FnMut(&mut dyn Tx) -> Result<(), Fail>) -> Result<(), LedgerError> {
        let path = self.path.clone();
        let e = |err: rusqlite::Error| LedgerError::Db {
            path: path.clone(),
            message: message(&err),
        };
        // Writers take the lock at the start: none fails on upgrading a read lock.
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(e)?;
        work(&mut SqliteTx(&tx)).map_err(|f| LedgerError::Db {
            path: path.clone(),
            message: f.message,
        })?;
        tx.commit().map_err(e)
    }
}

struct SqliteTx<'a>(&'a rusqlite::Transaction<'a>);

impl Tx for SqliteTx<'_> {
    fn execute(&mut self, sql: &str, params: &[Cell]) -> Result<u64, Fail> {
        let fail = |err: rusqlite::Error| Fail {
            message: message(&err),
            retry: false,
        };
        self.0
            .prepare_cached(sql)
            .and_then(|mut st| st.execute(rusqlite::params_from_iter(params)))
            .map(|n| n as u64)
            .map_err(fail)
    }
}

impl rusqlite::ToSql for Cell<'_> {
    fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
        match self {
            Cell::Text(v) => v.to_sql(),
            Cell::Int(v) => v.to_sql(),
            Cell::Real(v) => v.to_sql(),
            Cell::Bool(v) => v.to_sql(),
        }
    }
}

impl Row for rusqlite::Row<'_> {
    fn text(&self, i: usize) -> Result<Option<String>, String> {
        self.get(i).map_err(|e| e.to_string())
    }
    fn str(&self, i: usize) -> Result<Option<&str>, String> {
        self.get_ref(i)
            .and_then(|v| v.as_str_or_null().map_err(rusqlite::Error::from))
            .map_err(|e| e.to_string())
    }
    fn int(&self, i: usize) -> Result<Option<i64>, String> {
        self.get(i).map_err(|e| e.to_string())
    }
    fn real(&self, i: usize) -> Result<Option<f64>, String> {
        self.get(i).map_err(|e| e.to_string())
    }
    fn bool(&self, i: usize) -> Result<Option<bool>, String> {
        self.get(i).map_err(|e| e.to_string())
    }
}

/// A driver's error as the ledger says it (the file's own bytes never quoted).
fn message(err: &rusqlite::Error) -> String {
    match err {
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
    }
}
