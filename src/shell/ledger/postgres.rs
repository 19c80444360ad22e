//! The ledger in a PostgreSQL database, for a lab whose benches share one: the sync client
//! (rust-postgres), no TLS (a lab's own network; `sslmode=require` in the URL is refused by
//! the driver rather than silently ignored), the schema version in a one-row table
//! `launchbench_schema` (PostgreSQL has no `user_version`), migrations under an advisory lock.
//!
//! Concurrency: transactions run READ COMMITTED, set explicitly so a server whose default is
//! SERIALIZABLE behaves the same. Each write is a row-level upsert of rows keyed by their own
//! session, so two benches' transactions never touch one row and never read what the other
//! writes: nothing is lost and nothing needs a snapshot. A transaction that fails anyway with a
//! serialization failure or a deadlock (two rewrites of one session at once, or a server set
//! to stricter isolation) is simply run again, a few times.

use super::sql::{Cell, Dialect, Row, MIGRATIONS};
use super::{Fail, LedgerError, Store, Tx, SCHEMA_VERSION};
use postgres::config::Host;
use postgres::error::SqlState;
use postgres::types::ToSql;
use postgres::{Client, Config, IsolationLevel, NoTls, Statement};
use std::cell::RefCell;
use std::collections::HashMap;
use std::time::Duration;

/// How long a writer waits for a lock another holds (as SQLite's busy timeout).
const LOCK_TIMEOUT: Duration = Duration::from_secs(30);
/// How long a connection may take, unless the URL says (`connect_timeout`).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
/// Runs of a transaction that failed transiently before its failure is said.
const ATTEMPTS: u32 = 5;
/// The advisory lock migrations take (any constant; "lbench" in ASCII).
const MIGRATION_LOCK: i64 = 0x6c62_656e_6368;

const SCHEMA_TABLE: &str = "
CREATE TABLE launchbench_schema (
    one BOOLEAN PRIMARY KEY DEFAULT TRUE CHECK (one),
    version BIGINT NOT NULL
);
INSERT INTO launchbench_schema (version) VALUES (0);
";

pub(super) struct PgStore {
    // Reads take `&self` in the Ledger's API, the client `&mut`; the Ledger is used from one
    // thread at a time (it is Send, not Sync), and no borrow is held across another.
    client: RefCell<Client>,
    statements: RefCell<HashMap<String, Statement>>,
    config: Config,
    path: String,
}

impl PgStore {
    /// Opens the ledger at `url` (with `create`, a database without one is made one), its
    /// schema migrated to `target` ([`SCHEMA_VERSION`] but in tests of the migrations).
    pub(super) fn open(url: &str, name: &str, create: bool, target: i64) -> Result<PgStore, LedgerError> {
        let db = |message: String| LedgerError::Db {
            path: name.to_string(),
            message,
        };
        let mut config: Config = url.parse().map_err(|e: postgres::Error| db(message(&e)))?;
        if config.get_connect_timeout().is_none() {
            config.connect_timeout(CONNECT_TIMEOUT);
        }
        if config.get_application_name().is_none() {
            config.application_name("launchbench");
        }
        let client = connect(&config).map_err(|e| db(message(&e)))?;
        let mut store = PgStore {
            client: RefCell::new(client),
            statements: RefCell::new(HashMap::new()),
            config,
            path: name.to_string(),
        };
        store.prepare(create, target)?;
        Ok(store)
    }

    fn err(&self, e: &postgres::Error) -> LedgerError {
        LedgerError::Db {
            path: self.path.clone(),
            message: message(e),
        }
    }

    /// A connection the server closed (restarted, or idle too long behind a firewall) is
    /// opened again, once per call: the live writer keeps one for a whole session.
    fn reconnect_if_closed(&self) -> Result<(), LedgerError> {
        if self.client.borrow().is_closed() {
            let c = connect(&self.config).map_err(|e| self.err(&e))?;
            *self.client.borrow_mut() = c;
            self.statements.borrow_mut().clear();
        }
        Ok(())
    }

    /// The schema brought to `target`: version 0 with no tables is made a ledger (`create`)
    /// or missing; with tables, not a ledger.
    fn prepare(&mut self, create: bool, target: i64) -> Result<(), LedgerError> {
        let found = self.version()?;
        let newer = |found| LedgerError::Newer {
            path: self.path.clone(),
            found,
        };
        if found > SCHEMA_VERSION {
            return Err(newer(found));
        }
        if found >= target {
            return Ok(());
        }
        let path = self.path.clone();
        let client = self.client.get_mut();
        let e = |err: postgres::Error| LedgerError::Db {
            path: path.clone(),
            message: message(&err),
        };
        let mut tx = client.transaction().map_err(e)?;
        // Two benches opening a new ledger at once: one migrates, the other then finds it done.
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])
            .map_err(e)?;
        let now = version_in(&mut tx).map_err(e)?;
        if now > SCHEMA_VERSION {
            return Err(LedgerError::Newer { path, found: now });
        }
        if now == 0 {
            let tables: i64 = tx
                .query_one(
                    "SELECT count(*) FROM pg_catalog.pg_tables WHERE schemaname = current_schema() \
                     AND tablename <> 'launchbench_schema'",
                    &[],
                )
                .and_then(|r| r.try_get(0))
                .map_err(e)?;
            if tables > 0 {
                return Err(LedgerError::Foreign { path });
            }
            if !create {
                return Err(LedgerError::Missing { path });
            }
            if !has_schema_table(&mut tx).map_err(e)? {
                tx.batch_execute(SCHEMA_TABLE).map_err(e)?;
            }
        }
        for (v, sql) in MIGRATIONS.iter().enumerate().take(target as usize).skip(now as usize) {
            tx.batch_execute(&sql.sql(Dialect::Postgres)).map_err(e)?;
            tx.execute("UPDATE launchbench_schema SET version = $1", &[&(v as i64 + 1)])
                .map_err(e)?;
        }
        tx.commit().map_err(e)
    }
}

fn connect(config: &Config) -> Result<Client, postgres::Error> {
    let mut c = config.connect(NoTls)?;
    c.batch_execute(&format!("SET lock_timeout = '{}s'", LOCK_TIMEOUT.as_secs()))?;
    Ok(c)
}

fn has_schema_table(c: &mut impl postgres::GenericClient) -> Result<bool, postgres::Error> {
    c.query_one("SELECT to_regclass('launchbench_schema') IS NOT NULL", &[])?
        .try_get(0)
}

/// The schema version: 0 where there is no schema table.
fn version_in(c: &mut impl postgres::GenericClient) -> Result<i64, postgres::Error> {
    if !has_schema_table(c)? {
        return Ok(0);
    }
    c.query_one("SELECT version FROM launchbench_schema", &[])?.try_get(0)
}

fn bind<'a>(params: &'a [Cell<'a>]) -> Vec<&'a (dyn ToSql + Sync)> {
    params
        .iter()
        .map(|c| match c {
            Cell::Text(v) => v as &(dyn ToSql + Sync),
            Cell::Int(v) => v,
            Cell::Real(v) => v,
            Cell::Bool(v) => v,
        })
        .collect()
}

/// The prepared statement of `sql` (`?N`), prepared once per connection.
fn statement(
    c: &mut impl postgres::GenericClient,
    cache: &mut HashMap<String, Statement>,
    sql: &str,
) -> Result<Statement, postgres::Error> {
    if let Some(s) = cache.get(sql) {
        return Ok(s.clone());
    }
    let s = c.prepare(&Dialect::Postgres.params(sql))?;
    cache.insert(sql.to_string(), s.clone());
    Ok(s)
}

impl Store for PgStore {
    fn dialect(&self) -> Dialect {
        Dialect::Postgres
    }

    fn version(&self) -> Result<i64, LedgerError> {
        self.reconnect_if_closed()?;
        version_in(&mut *self.client.borrow_mut()).map_err(|e| self.err(&e))
    }

    fn query(
        &self,
        sql: &str,
        params: &[Cell],
        each: &mut dyn FnMut(&dyn Row) -> Result<(), String>,
    ) -> Result<(), LedgerError> {
        self.reconnect_if_closed()?;
        let rows = {
            let mut client = self.client.borrow_mut();
            let st = statement(&mut *client, &mut self.statements.borrow_mut(), sql).map_err(|e| self.err(&e))?;
            client.query(&st, &bind(params)).map_err(|e| self.err(&e))?
        };
        for r in &rows {
            each(r).map_err(|message| LedgerError::Db {
                path: self.path.clone(),
                message,
            })?;
        }
        Ok(())
    }

    fn transaction(&mut self, work: &mut dyn FnMut(&mut dyn Tx) -> Result<(), Fail>) -> Result<(), LedgerError> {
        let mut attempt = 1;
        loop {
            self.reconnect_if_closed()?;
            let fail = match self.try_transaction(work) {
                Ok(()) => return Ok(()),
                Err(f) => f,
            };
            if !fail.retry || attempt >= ATTEMPTS {
                return Err(LedgerError::Db {
                    path: self.path.clone(),
                    message: fail.message,
                });
            }
            // Backing off a little, longer each time, so the two do not collide again.
            std::thread::sleep(Duration::from_millis(10 << attempt));
            attempt += 1;
        }
    }
}

impl PgStore {
    fn try_transaction(&mut self, work: &mut dyn FnMut(&mut dyn Tx) -> Result<(), Fail>) -> Result<(), Fail> {
        let client = self.client.get_mut();
        let mut tx = client
            .build_transaction()
            .isolation_level(IsolationLevel::ReadCommitted)
            .start()
            .map_err(|e| fail(&e))?;
        // An error leaves the transaction to its drop, which rolls it back.
        work(&mut PgTx {
            tx: &mut tx,
            statements: self.statements.get_mut(),
        })?;
        tx.commit().map_err(|e| fail(&e))
    }
}

struct PgTx<'a, 'b> {
    tx: &'a mut postgres::Transaction<'b>,
    statements: &'a mut HashMap<String, Statement>,
}

impl Tx for PgTx<'_, '_> {
    fn execute(&mut self, sql: &str, params: &[Cell]) -> Result<u64, Fail> {
        let st = statement(self.tx, self.statements, sql).map_err(|e| fail(&e))?;
        self.tx.execute(&st, &bind(params)).map_err(|e| fail(&e))
    }
}

fn fail(e: &postgres::Error) -> Fail {
    let retry = matches!(
        e.code(),
        Some(c) if *c == SqlState::T_R_SERIALIZATION_FAILURE || *c == SqlState::T_R_DEADLOCK_DETECTED
    );
    Fail {
        message: message(e),
        retry,
    }
}

impl Row for postgres::Row {
    fn text(&self, i: usize) -> Result<Option<String>, String> {
        self.try_get(i).map_err(|e: postgres::Error| e.to_string())
    }
    fn str(&self, i: usize) -> Result<Option<&str>, String> {
        self.try_get(i).map_err(|e: postgres::Error| e.to_string())
    }
    fn int(&self, i: usize) -> Result<Option<i64>, String> {
        self.try_get(i).map_err(|e: postgres::Error| e.to_string())
    }
    fn real(&self, i: usize) -> Result<Option<f64>, String> {
        self.try_get(i).map_err(|e: postgres::Error| e.to_string())
    }
    fn bool(&self, i: usize) -> Result<Option<bool>, String> {
        self.try_get(i).map_err(|e: postgres::Error| e.to_string())
    }
}

/// A driver's error as the ledger says it: the server's own message where it sent one.
fn message(e: &postgres::Error) -> String {
    if e.code() == Some(&SqlState::LOCK_NOT_AVAILABLE) {
        return format!(
            "busy: another writer held a lock for more than {} s",
            LOCK_TIMEOUT.as_secs()
        );
    }
    let text = match e.as_db_error() {
        Some(db) => format!("{}: {}", db.severity(), db.message()),
        None => {
            let mut s = e.to_string();
            let mut source = std::error::Error::source(e);
            while let Some(c) = source {
                s = format!("{s}: {c}");
                source = c.source();
            }
            s
        }
    };
    crate::excerpt::escape(&text)
}

/// The URL as said in messages: made again from its parts, so its password (in the user part
/// or a `password=` parameter) is never among them. One that does not parse is named by its
/// scheme alone (its error says why).
pub(super) fn redacted(url: &str) -> String {
    let scheme = url.split("://").next().unwrap_or("postgres");
    let Ok(c) = url.parse::<Config>() else {
        return format!("{scheme}://…");
    };
    let user = c.get_user().map(|u| format!("{u}@")).unwrap_or_default();
    let ports = c.get_ports();
    let hosts: Vec<String> = c
        .get_hosts()
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let host = match h {
                Host::Tcp(h) if h.contains(':') => format!("[{h}]"),
                Host::Tcp(h) => h.clone(),
                Host::Unix(p) => format!("[{}]", p.display()),
            };
            match ports.get(i).or(ports.first()) {
                Some(p) => format!("{host}:{p}"),
                None => host,
            }
        })
        .collect();
    let db = c.get_dbname().map(|d| format!("/{d}")).unwrap_or_default();
    crate::excerpt::escape(&format!("{scheme}://{user}{}{db}", hosts.join(",")))
}

#[cfg(test)]
mod tests {
    use super::redacted;

    #[test]
    fn a_urls_password_is_never_in_its_name() {
        for (url, name) in [
            (
                "postgres://lab:s3cret@db.lab:5433/ledger",
                "postgres://lab@db.lab:5433/ledger",
            ),
            ("postgresql://lab:p%2Fw@db/ledger", "postgresql://lab@db:5432/ledger"),
            (
                "postgres://lab@db/ledger?password=s3cret&application_name=x",
                "postgres://lab@db:5432/ledger",
            ),
            ("postgres://lab:pa/ss@db/ledger", "postgres://…"),
        ] {
            let got = redacted(url);
            assert!(
                !got.contains("s3cret") && !got.contains("pa/ss") && !got.contains("p%2Fw"),
                "{got}"
            );
            if url.contains("pa/ss") {
                // Not a URL the driver reads: named by its scheme (or parsed some other way,
                // never with the password).
                assert!(got.starts_with("postgres://"), "{got}");
            } else {
                assert_eq!(got, name);
            }
        }
    }
}
