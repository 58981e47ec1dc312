//! A fresh PostgreSQL schema per test, on the server `QUADTUNE_TEST_POSTGRES`
//! names (`.ci/run` starts one and sets it).
//!
//! Tests never skip a real component in CI: with `CI` set and the variable
//! unset, [`fresh_schema`] panics. Outside CI it returns `None` and says on
//! stderr how to run them.

use std::sync::atomic::{AtomicU32, Ordering};

/// The environment variable holding the test server's URL.
pub const URL_VAR: &str = "QUADTUNE_TEST_POSTGRES";

/// A schema that lives as long as this value; its URL puts every table
/// there (`search_path`), so tests on one database are independent and run
/// in parallel.
pub struct Schema {
    base: String,
    pub name: String,
    /// The URL to give quadtune.
    pub url: String,
}

/// A new empty schema, or `None` (outside CI) when no server is configured.
pub fn fresh_schema(test: &str) -> Option<Schema> {
    let base = match std::env::var(URL_VAR) {
        Ok(url) if !url.trim().is_empty() => url,
        _ if std::env::var_os("CI").is_some() => panic!(
            "{URL_VAR} is not set, and CI is: the PostgreSQL tests must run in CI \
             (.ci/run starts a server and sets it)"
        ),
        _ => {
            eprintln!(
                "skipped {test}: set {URL_VAR}=postgres://USER:PASSWORD@127.0.0.1/DATABASE \
                 to run the PostgreSQL tests"
            );
            return None;
        }
    };
    static N: AtomicU32 = AtomicU32::new(0);
    let name = format!(
        "qt_{}_{}_{}",
        test.chars()
            .filter(|c| c.is_ascii_alphanumeric() || *c == '_')
            .take(30)
            .collect::<String>()
            .to_ascii_lowercase(),
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    );
    let mut client = postgres::Client::connect(&base, postgres::NoTls)
        .unwrap_or_else(|e| panic!("cannot connect to {URL_VAR}: {e}"));
    client
        .batch_execute(&format!(
            "DROP SCHEMA IF EXISTS {name} CASCADE; CREATE SCHEMA {name}"
        ))
        .unwrap();
    let sep = if base.contains('?') { '&' } else { '?' };
    let url = format!("{base}{sep}options=-csearch_path%3D{name}");
    Some(Schema { base, name, url })
}

impl Schema {
    /// Runs SQL in the schema, outside quadtune (to set up what a test needs).
    #[allow(dead_code)] // not every test binary that includes this file needs it
    pub fn execute(&self, sql: &str) {
        let mut client = postgres::Client::connect(&self.url, postgres::NoTls).unwrap();
        client.batch_execute(sql).unwrap();
    }
}

impl Drop for Schema {
    fn drop(&mut self) {
        if let Ok(mut client) = postgres::Client::connect(&self.base, postgres::NoTls) {
            let _ = client.batch_execute(&format!("DROP SCHEMA IF EXISTS {} CASCADE", self.name));
        }
    }
}
