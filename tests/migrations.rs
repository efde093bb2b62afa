//! The schema migrations keep what is stored: the migration that lets the monitoring history
//! hold refused observations (`decision = 'rejected'`) rebuilds the `decisions` table, and every
//! row stored before it (ids included) is still there after it.

use sqlx::Row;
use sqlx::sqlite::SqlitePoolOptions;

fn migration(name: &str) -> String {
    std::fs::read_to_string(format!("{}/migrations/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// Stores a decision of job `j1` at stage 0.
async fn insert(pool: &sqlx::SqlitePool, sequence: i64, decision: &str) -> sqlx::Result<()> {
    sqlx::query(
        "INSERT INTO decisions (job_id, stage, sequence, decision, reason, detail, source, \
         created_at) VALUES ('j1', 0, ?, ?, 'r', '{}', 'grpc', 0)",
    )
    .bind(sequence)
    .bind(decision)
    .execute(pool)
    .await
    .map(|_| ())
}

#[tokio::test]
async fn the_rejected_decisions_migration_keeps_every_stored_decision() {
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect("sqlite::memory:")
        .await
        .unwrap();
    sqlx::query("PRAGMA foreign_keys = ON")
        .execute(&pool)
        .await
        .unwrap();
    for m in [
        "20261212000001_jobs.sql",
        "20261212000002_decisions.sql",
        "20261213000001_batch_idempotency.sql",
    ] {
        sqlx::raw_sql(&migration(m)).execute(&pool).await.unwrap();
    }
    sqlx::query(
        "INSERT INTO jobs (id, name, status, spec, max_attempts, run_after, created_at, \
         updated_at) VALUES ('j1', 'job', 'succeeded', '{}', 3, 0, 0, 0)",
    )
    .execute(&pool)
    .await
    .unwrap();
    for (seq, d) in [(1, "continue"), (2, "correct"), (3, "halt")] {
        insert(&pool, seq, d).await.unwrap();
    }
    // Before: a refusal cannot be stored.
    assert!(insert(&pool, 4, "rejected").await.is_err());

    sqlx::raw_sql(&migration("20261213000002_rejected_decisions.sql"))
        .execute(&pool)
        .await
        .unwrap();

    let rows = sqlx::query("SELECT id, sequence, decision FROM decisions ORDER BY id")
        .fetch_all(&pool)
        .await
        .unwrap();
    let got: Vec<(i64, i64, String)> = rows
        .iter()
        .map(|r| (r.get(0), r.get(1), r.get(2)))
        .collect();
    assert_eq!(
        got,
        vec![
            (1, 1, "continue".to_string()),
            (2, 2, "correct".to_string()),
            (3, 3, "halt".to_string())
        ]
    );
    // After: a refusal is stored with the next id; anything else is still refused.
    insert(&pool, 4, "rejected").await.unwrap();
    let id: i64 = sqlx::query("SELECT id FROM decisions WHERE decision = 'rejected'")
        .fetch_one(&pool)
        .await
        .unwrap()
        .get(0);
    assert_eq!(id, 4);
    assert!(insert(&pool, 5, "bogus").await.is_err());
    // The job's decisions are still found through the index's columns, and a decision still
    // needs its job.
    assert!(
        sqlx::query(
            "INSERT INTO decisions (job_id, stage, sequence, decision, reason, detail, source, \
             created_at) VALUES ('nope', 0, 1, 'halt', 'r', '{}', 'grpc', 0)"
        )
        .execute(&pool)
        .await
        .is_err()
    );
    let n: i64 = sqlx::query("SELECT count(*) FROM sqlite_master WHERE name = 'decisions_job'")
        .fetch_one(&pool)
        .await
        .unwrap()
        .get(0);
    assert_eq!(n, 1);
}
