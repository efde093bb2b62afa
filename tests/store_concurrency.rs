//! The SQLite store under concurrent writers: submits that read before they write (idempotency
//! keys, batches) never fail with "database is locked" while a worker writes its heartbeat and
//! progress, and every job submitted is stored exactly once.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use layup::service::store::{NewJob, Store};

fn job(name: &str, key: Option<String>) -> NewJob {
    NewJob {
        name: name.to_string(),
        spec: format!("{{\"name\":\"{name}\"}}"),
        priority: 0,
        exhaustive: false,
        idempotency_key: key,
        max_attempts: 3,
        keep: false,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn keyed_submits_and_batches_succeed_while_a_worker_writes_heartbeats() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("layup.db").display());
    let store = Store::open(&url).await.unwrap();

    // A running job whose worker renews its lease and writes progress as fast as it can.
    store.insert_job(&job("running", None), None).await.unwrap();
    let claimed = store.claim("worker-1", 60.0, 10).await.unwrap().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let beats = {
        let (store, stop, id) = (store.clone(), stop.clone(), claimed.id.clone());
        tokio::spawn(async move {
            let mut n = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let progress = format!("{{\"done\":{n}}}");
                store
                    .heartbeat(&id, "worker-1", 60.0, Some(&progress))
                    .await
                    .expect("heartbeat");
                n += 1;
            }
            n
        })
    };

    const CLIENTS: usize = 4;
    const PER_CLIENT: usize = 40;
    let mut clients = Vec::new();
    for c in 0..CLIENTS {
        let store = store.clone();
        clients.push(tokio::spawn(async move {
            let mut ids = Vec::new();
            for i in 0..PER_CLIENT {
                // Every key is submitted twice (an MES retrying): the second answers the first job.
                let key = format!("client-{c}-job-{i}");
                let (first, new) = store
                    .insert_job(&job("keyed", Some(key.clone())), None)
                    .await
                    .unwrap_or_else(|e| panic!("submit {key}: {e}"));
                assert!(new, "{key} is new");
                let (again, new) = store
                    .insert_job(&job("keyed", Some(key.clone())), None)
                    .await
                    .unwrap_or_else(|e| panic!("re-submit {key}: {e}"));
                assert!(!new, "{key} re-submitted");
                assert_eq!(first.id, again.id);
                ids.push(first.id);
                if i % 10 == 0 {
                    let bkey = format!("client-{c}-batch-{i}");
                    let jobs = [job("b0", None), job("b1", None)];
                    let request = format!("{{\"batch\":\"{bkey}\"}}");
                    store
                        .insert_batch("nightly", &jobs, Some(&bkey), &request)
                        .await
                        .unwrap_or_else(|e| panic!("batch {bkey}: {e}"));
                }
            }
            ids
        }));
    }
    let mut all = Vec::new();
    for c in clients {
        all.extend(c.await.unwrap());
    }
    stop.store(true, Ordering::Relaxed);
    let n_beats = beats.await.unwrap();
    assert!(n_beats > 0);

    all.sort();
    all.dedup();
    assert_eq!(all.len(), CLIENTS * PER_CLIENT, "one job per key");
    // 1 running job + keyed jobs + 2 per batch (4 batches per client).
    let (count,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM jobs")
        .fetch_one(&sqlx::SqlitePool::connect(&url).await.unwrap())
        .await
        .unwrap();
    assert_eq!(count as usize, 1 + CLIENTS * PER_CLIENT + CLIENTS * 4 * 2);
    store.close().await;
}

/// A worker that dies with the process (its lease expires) costs the job no attempt: the next
/// claim runs the same attempt again and counts the death; the dead worker's writes are fenced
/// off; and a job whose worker dies `max_lease_expiries` times fails with `lease_expired`
/// instead of being claimed forever (it may be what kills the server).
#[tokio::test(flavor = "multi_thread")]
async fn a_dead_worker_costs_no_attempt_and_a_job_that_keeps_killing_its_worker_fails() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("layup.db").display());
    let store = Store::open(&url).await.unwrap();
    let (row, _) = store.insert_job(&job("poison", None), None).await.unwrap();
    let expire = || tokio::time::sleep(std::time::Duration::from_millis(20));
    // Leases of 1 ms: each expires before the next claim.
    let first = store.claim("w0", 0.001, 3).await.unwrap().unwrap();
    assert_eq!((first.id.as_str(), first.attempt), (row.id.as_str(), 1));
    for k in 1..3 {
        expire().await;
        let again = store
            .claim(&format!("w{k}"), 0.001, 3)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((again.id.as_str(), again.attempt), (row.id.as_str(), 1));
        let r = store.get_job(&row.id).await.unwrap().unwrap();
        assert_eq!(
            (r.status.as_str(), r.attempts, r.lease_expiries),
            ("running", 1, k)
        );
    }
    // The first (dead) worker's heartbeat finds the job held by another.
    assert_eq!(
        store.heartbeat(&row.id, "w0", 60.0, None).await.unwrap(),
        layup::service::queue::Heartbeat::Lost
    );
    // The third death: not claimed again, failed, the attempts untouched.
    expire().await;
    assert!(store.claim("w3", 0.001, 3).await.unwrap().is_none());
    let r = store.get_job(&row.id).await.unwrap().unwrap();
    assert_eq!((r.status.as_str(), r.attempts), ("failed", 1));
    assert_eq!(r.error_kind.as_deref(), Some("lease_expired"));
    let message = r.error.unwrap();
    assert!(
        message.contains("3 times") && message.contains("max_lease_expiries"),
        "{message}"
    );
}

/// A lease whose holder is known dead (a server on this host killed) is brought forward: the
/// job's first death at once, its second after the wait the caller gives for a second death
/// (the lease itself an hour long: without this the job could not be claimed for an hour); a
/// lease whose holder runs, or one renewed meanwhile, is left alone.
#[tokio::test(flavor = "multi_thread")]
async fn a_lease_of_a_dead_holder_is_brought_forward_by_the_wait_for_its_death() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("layup.db").display());
    let store = Store::open(&url).await.unwrap();
    let hour = 3600.0;
    let (row, _) = store.insert_job(&job("killed", None), None).await.unwrap();
    assert_eq!(
        store.claim("dead-0", hour, 20).await.unwrap().unwrap().id,
        row.id
    );
    let (alive, _) = store.insert_job(&job("alive", None), None).await.unwrap();
    assert_eq!(
        store.claim("alive", hour, 20).await.unwrap().unwrap().id,
        alive.id
    );
    let dead = |o: &str| o.starts_with("dead");
    // Waits in seconds by death: none for the first, 0.3 s for the second.
    let wait = |death: i64| if death <= 1 { 0.0 } else { 0.3 };
    let ids = store.expire_dead_leases(dead, wait).await.unwrap();
    assert_eq!(ids, vec![row.id.clone()]);
    let again = store.claim("dead-1", hour, 20).await.unwrap().unwrap();
    assert_eq!((again.id.as_str(), again.attempt), (row.id.as_str(), 1));
    let r = store.get_job(&row.id).await.unwrap().unwrap();
    assert_eq!(r.lease_expiries, 1);
    // Its second death: not before 0.3 s.
    let t = std::time::Instant::now();
    let ids = store.expire_dead_leases(dead, wait).await.unwrap();
    assert_eq!(ids, vec![row.id.clone()]);
    let early = store.claim("dead-2", hour, 20).await.unwrap();
    if t.elapsed().as_secs_f64() < 0.3 {
        assert!(
            early.is_none(),
            "claimed before the wait for a second death"
        );
    }
    tokio::time::sleep(std::time::Duration::from_millis(350)).await;
    // Already brought forward: a second look changes nothing.
    assert!(
        store
            .expire_dead_leases(dead, wait)
            .await
            .unwrap()
            .is_empty()
    );
    let third = store.claim("w", hour, 20).await.unwrap().unwrap();
    assert_eq!(third.id, row.id);
    let r = store.get_job(&row.id).await.unwrap().unwrap();
    assert_eq!((r.attempts, r.lease_expiries), (1, 2));
    // The live holder's job is untouched.
    let a = store.get_job(&alive.id).await.unwrap().unwrap();
    assert_eq!((a.status.as_str(), a.lease_expiries), ("running", 0));
    assert!(store.claim("x", hour, 20).await.unwrap().is_none());
}

/// Two servers on one database file judging in one execution: a decision judged on a state the
/// execution has moved on from is not stored (the conditional write answers `Stale`), so every
/// stored decision was judged on the state the one before left.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_decision_judged_on_a_stale_execution_is_not_stored() {
    use layup::service::store::{DecisionStored, NewDecision};
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("layup.db").display());
    let a = Store::open(&url).await.unwrap();
    let b = Store::open(&url).await.unwrap();
    let id = a
        .insert_job(&job("executed", None), None)
        .await
        .unwrap()
        .0
        .id;
    let row = |sequence: i64, state: &'static str| {
        let d = NewDecision {
            job_id: &id,
            execution_id: Some("ply-1"),
            stage: 0,
            sequence,
            decision: "continue",
            reason: "ok",
            detail: "{}",
            source: "grpc",
        };
        (d, state)
    };
    let (d, s) = row(1, "{\"stages\":[],\"n\":1}");
    assert_eq!(
        a.insert_decision(&d, Some(s), Some(0)).await.unwrap(),
        DecisionStored::Stored {
            observations: Some(1)
        }
    );
    // The other server had taken the execution up before that decision.
    let (d, s) = row(2, "{\"stages\":[],\"n\":2}");
    assert_eq!(
        b.insert_decision(&d, Some(s), Some(0)).await.unwrap(),
        DecisionStored::Stale { observations: 1 }
    );
    let stored = b.get_execution(&id, "ply-1").await.unwrap().unwrap();
    assert_eq!(
        (stored.observations, stored.state.as_str()),
        (1, "{\"stages\":[],\"n\":1}")
    );
    assert_eq!(
        b.list_decisions(&id, Some("ply-1"), 100)
            .await
            .unwrap()
            .len(),
        1
    );

    // Writers on both stores, each retrying on the count it last read: all land, one by one.
    const WRITERS: usize = 4;
    const EACH: i64 = 15;
    let mut tasks = Vec::new();
    for w in 0..WRITERS {
        let store = if w % 2 == 0 { a.clone() } else { b.clone() };
        let id = id.clone();
        tasks.push(tokio::spawn(async move {
            let mut stale = 0;
            for i in 0..EACH {
                loop {
                    let seen = store.execution_observations(&id, "ply-1").await.unwrap();
                    let d = NewDecision {
                        job_id: &id,
                        execution_id: Some("ply-1"),
                        stage: 0,
                        sequence: 100 * w as i64 + i,
                        decision: "continue",
                        reason: "ok",
                        detail: "{}",
                        source: "grpc",
                    };
                    match store.insert_decision(&d, None, Some(seen)).await.unwrap() {
                        DecisionStored::Stored { observations } => {
                            assert_eq!(observations, Some(seen + 1));
                            break;
                        }
                        DecisionStored::Stale { observations } => {
                            assert!(observations > seen);
                            stale += 1;
                        }
                    }
                }
            }
            stale
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    let total = 1 + WRITERS as i64 * EACH;
    let stored = a.get_execution(&id, "ply-1").await.unwrap().unwrap();
    assert_eq!(stored.observations, total);
    assert_eq!(
        a.list_decisions(&id, Some("ply-1"), 1000)
            .await
            .unwrap()
            .len() as i64,
        total
    );
}

/// A mold deleted while a job naming it is submitted: either the job is stored and the mold
/// kept (the deletion refused), or the mold is gone and the job refused naming `mold.id` —
/// never a stored job whose mold is gone.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_mold_and_a_job_naming_it_are_never_deleted_and_stored_at_once() {
    use layup::service::retention::MoldDeletion;
    use layup::service::store::StoreError;
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("layup.db").display());
    let store = Store::open(&url).await.unwrap();
    let (mut kept, mut deleted) = (0, 0);
    for round in 0..30 {
        let mold = store
            .insert_mold(&layup::service::store::NewMold {
                name: "m",
                format: "stl",
                unit: "m",
                bytes: b"solid m\nendsolid m\n",
                vertices: 3,
                triangles: 1,
                geometry: layup::service::store::MoldGeometry {
                    bounds_min_m: [0.0; 3],
                    bounds_max_m: [1.0, 1.0, 0.0],
                    area_m2: 0.5,
                    reoriented_triangles: 0,
                },
                idempotency_key: None,
            })
            .await
            .unwrap()
            .0;
        let job = NewJob {
            spec: format!(
                "{{\"name\":\"r{round}\",\"mold\":{{\"id\":\"{}\"}}}}",
                mold.id
            ),
            ..job(&format!("r{round}"), None)
        };
        let (a, b) = (store.clone(), store.clone());
        let id = mold.id.clone();
        let del = tokio::spawn(async move { a.delete_mold(&id).await.unwrap() });
        let ins = tokio::spawn(async move { b.insert_job(&job, None).await });
        let (del, ins) = (del.await.unwrap(), ins.await.unwrap());
        match (del, ins) {
            (MoldDeletion::InUse { count: 1, .. }, Ok(_)) => kept += 1,
            (MoldDeletion::Deleted, Err(StoreError::MoldGone { id, field })) => {
                assert_eq!((id.as_str(), field.as_str()), (mold.id.as_str(), "mold.id"));
                deleted += 1;
            }
            (d, i) => panic!("round {round}: deletion {d:?} with submit {i:?}"),
        }
        let still = store.get_mold(&mold.id).await.unwrap().is_some();
        let named = store
            .list_jobs(&layup::service::store::JobFilter {
                limit: 500,
                ..Default::default()
            })
            .await
            .unwrap()
            .iter()
            .any(|j| j.name == format!("r{round}"));
        assert!(
            still || !named,
            "round {round}: a stored job names a deleted mold"
        );
    }
    assert_eq!(kept + deleted, 30);
}

/// A job whose cancellation is requested while it runs ends cancelled when its worker gives it
/// back at shutdown or retries it after a retryable failure — it is not queued again, where the
/// queue (which claims no job with a cancellation pending) would leave it for ever; a job left
/// queued that way by an older version is cancelled at the next claim.
#[tokio::test(flavor = "multi_thread")]
async fn a_running_job_cancelled_is_never_left_queued() {
    use layup::service::queue::Failure;
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("layup.db").display());
    let store = Store::open(&url).await.unwrap();
    let status = |id: String| {
        let store = store.clone();
        async move {
            let j = store.get_job(&id).await.unwrap().unwrap();
            (j.status, j.finished_at.is_some())
        }
    };

    // Given back at shutdown.
    let a = store.insert_job(&job("a", None), None).await.unwrap().0.id;
    assert_eq!(store.claim("w", 60.0, 10).await.unwrap().unwrap().id, a);
    store.cancel(&a).await.unwrap();
    assert_eq!(status(a.clone()).await.0, "running");
    assert!(store.release(&a, "w").await.unwrap());
    assert_eq!(status(a.clone()).await, ("cancelled".to_string(), true));

    // A retryable failure with attempts left.
    let b = store.insert_job(&job("b", None), None).await.unwrap().0.id;
    assert_eq!(store.claim("w", 60.0, 10).await.unwrap().unwrap().id, b);
    store.cancel(&b).await.unwrap();
    let f = Failure {
        kind: "internal".into(),
        message: "worker thread died".into(),
        detail: None,
        retryable: true,
    };
    assert!(store.fail(&b, "w", &f, 0.0, 0.0).await.unwrap());
    assert_eq!(status(b.clone()).await, ("cancelled".to_string(), true));

    // Left queued with its cancellation pending (as an older version's shutdown did).
    let c = store.insert_job(&job("c", None), None).await.unwrap().0.id;
    assert_eq!(store.claim("w", 60.0, 10).await.unwrap().unwrap().id, c);
    store.cancel(&c).await.unwrap();
    {
        use sqlx::ConnectOptions;
        let mut conn = url
            .parse::<sqlx::sqlite::SqliteConnectOptions>()
            .unwrap()
            .connect()
            .await
            .unwrap();
        sqlx::query(
            "UPDATE jobs SET status = 'queued', lease_owner = NULL, lease_expires_at = NULL \
             WHERE id = ?",
        )
        .bind(&c)
        .execute(&mut conn)
        .await
        .unwrap();
    }
    assert_eq!(status(c.clone()).await.0, "queued");
    assert!(store.claim("w", 60.0, 10).await.unwrap().is_none());
    assert_eq!(status(c.clone()).await, ("cancelled".to_string(), true));
    assert_eq!(store.queue_depth().await.unwrap(), 0);
}
