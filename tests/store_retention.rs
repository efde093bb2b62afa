//! Automatic retention (`retain_finished_s`): a sweep deletes the finished jobs nobody has used
//! since the cutoff (no decision, no execution update) with their plans, and a batch only when
//! every one of its jobs is such (or it has none left); what is queued, recently finished or
//! still executed stays, as do the batches holding them.

use layup::service::store::{JobFilter, JobRow, NewDecision, NewJob, Store, now_ms};

async fn batch_jobs(store: &Store, batch_id: &str) -> Vec<JobRow> {
    store
        .list_jobs(&JobFilter {
            batch_id: Some(batch_id.to_string()),
            limit: 500,
            ..JobFilter::default()
        })
        .await
        .unwrap()
}

fn job(name: &str, priority: i64) -> NewJob {
    NewJob {
        name: name.to_string(),
        spec: format!("{{\"name\":\"{name}\"}}"),
        priority,
        exhaustive: false,
        idempotency_key: None,
        max_attempts: 3,
        keep: false,
    }
}

/// Claims the next job and completes it with a plan; returns its id.
async fn finish_next(store: &Store) -> String {
    let j = store
        .claim("w", 60.0, 10)
        .await
        .unwrap()
        .expect("a queued job");
    assert!(store.complete(&j.id, "w", "{}", None).await.unwrap());
    j.id
}

async fn pause() {
    tokio::time::sleep(std::time::Duration::from_millis(5)).await;
}

#[tokio::test]
async fn unused_finished_jobs_expire_with_their_batches_and_used_or_active_ones_stay() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("layup.db").display());
    let store = Store::open(&url).await.unwrap();

    // Claimed in this order (priority 0, oldest first; a pause between submits so that no two
    // share a millisecond); the priority −1 jobs stay queued.
    let (a, _) = store.insert_job(&job("a", 0), None).await.unwrap();
    pause().await;
    let (x, _) = store
        .insert_batch("x", &[job("x1", 0), job("x2", 0)], None, "{}")
        .await
        .unwrap();
    pause().await;
    let (y, _) = store
        .insert_batch("y", &[job("y1", 0), job("y2", -1)], None, "{}")
        .await
        .unwrap();
    pause().await;
    let (b, _) = store.insert_job(&job("b", 0), None).await.unwrap();
    pause().await;
    let (c, _) = store.insert_job(&job("c", -1), None).await.unwrap();
    pause().await;
    let (e, _) = store.insert_job(&job("e", 0), None).await.unwrap();
    pause().await;
    let (z, _) = store
        .insert_batch("z", &[job("z1", 0)], None, "{}")
        .await
        .unwrap();
    let mut finished = Vec::new();
    for _ in 0..7 {
        finished.push(finish_next(&store).await);
    }
    assert_eq!(finished[0], a.id);
    assert_eq!(finished[4], b.id);
    assert_eq!(finished[5], e.id);
    // Batch z emptied by hand: its one job deleted.
    store.delete_job(&finished[6]).await.unwrap();

    pause().await;
    let cutoff = now_ms();
    pause().await;
    // Used after the cutoff: a decision on b (a cell executing its plan).
    let d = NewDecision {
        job_id: &b.id,
        execution_id: Some("ply-1"),
        stage: 0,
        sequence: 1,
        decision: "continue",
        reason: "within tolerance",
        detail: "{}",
        source: "rest",
    };
    store
        .insert_decision(&d, Some("{\"stages\":[]}"), None)
        .await
        .unwrap();
    // And one without an execution on e (a session of its own).
    let d = NewDecision {
        job_id: &e.id,
        execution_id: None,
        ..d
    };
    store.insert_decision(&d, None, None).await.unwrap();
    // Finished after the cutoff.
    let (late, _) = store.insert_job(&job("late", 0), None).await.unwrap();
    assert_eq!(finish_next(&store).await, late.id);

    let swept = store.delete_expired(cutoff, 100).await.unwrap();
    // a, and batch x with x1 and x2; batch z (empty).
    assert_eq!(swept.jobs, 3, "{swept:?}");
    assert_eq!(swept.batches, 2, "{swept:?}");
    assert!(store.get_job(&a.id).await.unwrap().is_none());
    assert!(store.get_plan(&a.id).await.unwrap().is_none());
    for id in &finished[1..3] {
        assert!(store.get_job(id).await.unwrap().is_none(), "x's job {id}");
    }
    assert!(store.get_batch(&x.id).await.unwrap().is_none());
    assert!(store.get_batch(&z.id).await.unwrap().is_none());
    // y keeps its finished job while the other is queued; b (used), c (queued), late stay.
    assert!(store.get_batch(&y.id).await.unwrap().is_some());
    assert!(store.get_job(&finished[3]).await.unwrap().is_some());
    for id in [&b.id, &c.id, &e.id, &late.id] {
        assert!(store.get_job(id).await.unwrap().is_some(), "{id}");
    }
    assert!(store.get_plan(&b.id).await.unwrap().is_some());
    assert_eq!(store.list_executions(&b.id, 10).await.unwrap().len(), 1);
    // Nothing more to do at the same cutoff.
    let again = store.delete_expired(cutoff, 100).await.unwrap();
    assert_eq!((again.jobs, again.batches), (0, 0));

    // y's last job finished after the cutoff: y stays at it.
    let y2 = store.claim("w", 60.0, 10).await.unwrap().unwrap();
    assert!(store.complete(&y2.id, "w", "{}", None).await.unwrap());
    store.delete_expired(cutoff, 100).await.unwrap();
    assert!(store.get_batch(&y.id).await.unwrap().is_some());
    // Once the cutoff has passed everything, y goes with both jobs; at most one standalone job
    // and one batch per transaction when asked.
    pause().await;
    let later = now_ms() + 1;
    let one = store.delete_expired(later, 1).await.unwrap();
    // At most one standalone job (b, the oldest finished, now unused too) and one batch (y).
    assert_eq!((one.jobs, one.batches), (3, 1), "{one:?}");
    assert!(store.get_batch(&y.id).await.unwrap().is_none());
    assert!(store.get_job(&b.id).await.unwrap().is_none());
    assert!(store.get_job(&late.id).await.unwrap().is_some());
    assert!(store.get_job(&c.id).await.unwrap().is_some());
}

/// A kept job (`keep` at submit, or set later) outlives the retention period, and so does the
/// batch holding it; given back to retention, it goes at the next sweep. An explicit delete
/// still deletes it.
#[tokio::test]
async fn kept_jobs_and_their_batches_outlive_retention_until_given_back() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("layup.db").display());
    let store = Store::open(&url).await.unwrap();
    let kept_at_submit = NewJob {
        keep: true,
        ..job("kept", 0)
    };
    let (k, _) = store.insert_job(&kept_at_submit, None).await.unwrap();
    assert!(k.keep);
    pause().await;
    let (plain, _) = store.insert_job(&job("plain", 0), None).await.unwrap();
    assert!(!plain.keep);
    pause().await;
    let (bx, _) = store
        .insert_batch("x", &[job("x1", 0), job("x2", 0)], None, "{}")
        .await
        .unwrap();
    for _ in 0..4 {
        finish_next(&store).await;
    }
    let x_jobs = batch_jobs(&store, &bx.id).await;
    assert_eq!(x_jobs.len(), 2);
    // One of x's jobs kept after it finished.
    let row = store.set_keep(&x_jobs[0].id, true).await.unwrap().unwrap();
    assert!(row.keep);
    assert!(store.set_keep("no-such-job", true).await.unwrap().is_none());

    pause().await;
    let later = now_ms() + 1;
    let swept = store.delete_expired(later, 100).await.unwrap();
    assert_eq!(
        (swept.jobs, swept.batches),
        (1, 0),
        "only `plain`: {swept:?}"
    );
    assert!(store.get_job(&plain.id).await.unwrap().is_none());
    assert!(store.get_job(&k.id).await.unwrap().is_some());
    assert!(store.get_batch(&bx.id).await.unwrap().is_some());
    assert_eq!(batch_jobs(&store, &bx.id).await.len(), 2);

    // Given back: the batch goes with both jobs; the job kept at submit stays.
    assert!(
        !store
            .set_keep(&x_jobs[0].id, false)
            .await
            .unwrap()
            .unwrap()
            .keep
    );
    let later = now_ms() + 1;
    let swept = store.delete_expired(later, 100).await.unwrap();
    assert_eq!((swept.jobs, swept.batches), (2, 1), "{swept:?}");
    assert!(store.get_batch(&bx.id).await.unwrap().is_none());
    assert!(store.get_job(&k.id).await.unwrap().is_some());
    // An explicit delete is not retention: it deletes a kept job.
    store.delete_job(&k.id).await.unwrap();
    assert!(store.get_job(&k.id).await.unwrap().is_none());
}
