//! PostgreSQL: a pool of connections (deadpool) and the schema's migrations (refinery, from
//! `migrations/`, applied when the hub opens).

use crate::Failure;

mod embedded {
    refinery::embed_migrations!("migrations");
}

/// The hub's pool of PostgreSQL connections.
pub type Pool = deadpool_postgres::Pool;

/// A pool of connections to the database at `url`.
pub fn pool(url: &str) -> Result<deadpool_postgres::Pool, Failure> {
    let config: tokio_postgres::Config = url
        .parse()
        .map_err(|e| Failure::Config(format!("the database URL {url:?}: {e}")))?;
    let manager = deadpool_postgres::Manager::from_config(
        config,
        tokio_postgres::NoTls,
        deadpool_postgres::ManagerConfig {
            recycling_method: deadpool_postgres::RecyclingMethod::Fast,
        },
    );
    deadpool_postgres::Pool::builder(manager)
        .max_size(16)
        .wait_timeout(Some(std::time::Duration::from_secs(10)))
        .create_timeout(Some(std::time::Duration::from_secs(10)))
        .runtime(deadpool_postgres::Runtime::Tokio1)
        .build()
        .map_err(|e| Failure::Config(format!("the database pool: {e}")))
}

/// Applies the migrations the database lacks.
pub async fn migrate(pool: &deadpool_postgres::Pool) -> Result<(), Failure> {
    let mut client = pool.get().await?;
    let report = embedded::migrations::runner()
        .run_async(&mut **client)
        .await
        .map_err(|e| Failure::Config(format!("the database's migrations: {e}")))?;
    for m in report.applied_migrations() {
        tracing::info!(migration = %m, "applied");
    }
    Ok(())
}
