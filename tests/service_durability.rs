//! The queue under stress, black-box: `kill -9` of the server during a running job (restart
//! finishes it; nothing lost or duplicated; at once, whatever the lease, on the same host),
//! cancellation of a running job within a second, reads answering while every worker plans, and
//! SIGTERM giving the running job back; a monitored execution resumed after `kill -9`.

mod support;

use std::time::{Duration, Instant};

use support::*;

const LONG: Duration = Duration::from_secs(180);

fn ids(list: &serde_json::Value) -> Vec<String> {
    let mut v: Vec<String> = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap().to_string())
        .collect();
    v.sort();
    v
}

#[tokio::test(flavor = "multi_thread")]
async fn kill_9_during_a_running_job_then_restart_finishes_it() {
    let mut s = Server::start(1, &[]);
    // A finished job whose plan must survive.
    let (_, done) = submit(&s, &table_job(), None).await;
    let done_id = done["id"].as_str().unwrap().to_string();
    wait_job(&s, &done_id, LONG, status_is("succeeded")).await;
    let (_, done_plan) = get_json(&s, &format!("/v1/jobs/{done_id}/plan")).await;
    // A running job, and one queued behind it (one worker).
    let (_, running) = submit(&s, &slow_job("killed mid-plan"), None).await;
    let run_id = running["id"].as_str().unwrap().to_string();
    let (code, queued) = submit(&s, &table_job(), Some("queued-behind")).await;
    let queued_id = queued["id"]
        .as_str()
        .unwrap_or_else(|| panic!("the queued submit answered {code}: {queued}"))
        .to_string();
    wait_job(&s, &run_id, LONG, planning).await;
    let (_, before) = get_json(&s, "/v1/jobs").await;

    s.kill9();
    s.restart();

    let after_run = wait_job(&s, &run_id, LONG, status_is("succeeded")).await;
    // The killed attempt is not a failed one: the same attempt again, the worker's death
    // counted apart.
    assert_eq!(after_run["attempts"], 1, "{after_run}");
    assert_eq!(after_run["lease_expiries"], 1, "{after_run}");
    let after_queued = wait_job(&s, &queued_id, LONG, status_is("succeeded")).await;
    assert_eq!(after_queued["attempts"], 1);
    let (_, after) = get_json(&s, "/v1/jobs").await;
    assert_eq!(ids(&before), ids(&after), "no job lost or duplicated");
    let (_, plan_again) = get_json(&s, &format!("/v1/jobs/{done_id}/plan")).await;
    assert_eq!(done_plan, plan_again, "a finished plan survives the kill");
    let (code, p) = get_json(&s, &format!("/v1/jobs/{run_id}/plan")).await;
    assert_eq!(code, 200);
    assert_eq!(p["stages"].as_array().unwrap().len(), 3);
    // The re-submit key still answers with the same job after the restart.
    let (code, again) = submit(&s, &table_job(), Some("queued-behind")).await;
    assert_eq!((code, &again["id"]), (200, &queued["id"]));
}

/// A restarted server on the same host sees that the killed worker's process is gone and
/// takes its job at once: with an hour-long lease the job could not finish otherwise.
#[tokio::test(flavor = "multi_thread")]
async fn a_restart_takes_a_killed_workers_job_without_waiting_for_its_lease() {
    let mut s = Server::start(1, &[("LAYUP_LEASE_S", "3600"), ("LAYUP_HEARTBEAT_S", "1")]);
    let (_, running) = submit(&s, &slow_job("killed under a long lease"), None).await;
    let id = running["id"].as_str().unwrap().to_string();
    wait_job(&s, &id, LONG, planning).await;
    s.kill9();
    s.restart();
    let after = wait_job(&s, &id, LONG, status_is("succeeded")).await;
    assert_eq!(after["attempts"], 1, "{after}");
    assert_eq!(after["lease_expiries"], 1, "{after}");
}

/// One observation on a new Monitor stream, its decision.
async fn judge_one(
    s: &Server,
    o: layup::service::proto::Observation,
) -> layup::service::proto::Decision {
    let mut out = s
        .grpc_client()
        .await
        .monitor(tokio_stream::iter(vec![o]))
        .await
        .unwrap()
        .into_inner();
    out.message().await.unwrap().unwrap()
}

/// An execution's monitoring session survives `kill -9`: the table job's stage 1 corrected in
/// execution `ply-7` (3 cm more droop than predicted), the server killed and restarted, and a
/// new stream naming `ply-7` judges stage 1 against the corrected reference the stored state
/// holds — not against the plan's archive, as a new execution does.
#[tokio::test(flavor = "multi_thread")]
async fn a_monitored_execution_resumes_after_kill_9() {
    use layup::service::proto;
    let mut s = Server::start(1, &[]);
    let (_, job) = submit(&s, &table_job(), None).await;
    let id = job["id"].as_str().unwrap().to_string();
    wait_job(&s, &id, LONG, status_is("succeeded")).await;
    let (_, plan) = get_json(&s, &format!("/v1/jobs/{id}/plan")).await;
    let droop = plan["stages"][1]["constraints"]["droop"]["value"]
        .as_f64()
        .unwrap();
    let obs = |seq: u64, execution: &str| proto::Observation {
        job_id: id.clone(),
        execution_id: execution.into(),
        stage: 1,
        sequence: seq,
        measured: vec![proto::MeasuredConstraint {
            name: "droop".into(),
            value: droop + 0.03,
        }],
        ..Default::default()
    };
    let reference = |d: &proto::Decision| {
        d.errors
            .iter()
            .find(|e| e.name == "droop")
            .unwrap()
            .archived
    };
    let d1 = judge_one(&s, obs(1, "ply-7")).await;
    assert_eq!(
        d1.case,
        proto::DecisionCase::Correct as i32,
        "{}",
        d1.reason
    );
    let path = format!("/v1/jobs/{id}/executions/ply-7?state=true");
    let (_, before) = get_json(&s, &path).await;
    let expected = before["state"]["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|st| st["stage"] == 1)
        .unwrap()["corrected"]["constraints"]["droop"]["value"]
        .as_f64()
        .unwrap();
    assert!((expected - droop).abs() > 1e-6, "{before}");

    s.kill9();
    s.restart();

    let (_, after) = get_json(&s, &path).await;
    assert_eq!(after["state"], before["state"]);
    let d2 = judge_one(&s, obs(2, "ply-7")).await;
    assert_eq!(reference(&d2), expected, "{}", d2.reason);
    let fresh = judge_one(&s, obs(3, "ply-8")).await;
    assert_eq!(reference(&fresh), droop);
}

#[tokio::test(flavor = "multi_thread")]
async fn cancel_stops_a_running_job_within_a_second() {
    let s = Server::start(1, &[]);
    let (_, j) = submit(&s, &slow_job("to cancel"), None).await;
    let id = j["id"].as_str().unwrap().to_string();
    wait_job(&s, &id, LONG, planning).await;
    let t = Instant::now();
    let r = client()
        .post(s.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let v = wait_job(&s, &id, Duration::from_secs(10), status_is("cancelled")).await;
    let took = t.elapsed();
    assert!(
        took < Duration::from_secs(1),
        "cancelled after {took:?}: {v}"
    );
    assert!(v["cancel_requested"].as_bool().unwrap());
    let (code, e) = get_json(&s, &format!("/v1/jobs/{id}/plan")).await;
    assert_eq!((code, e["error"].as_str()), (409, Some("no_plan")));
    // The worker is free again: the next job runs.
    let (_, k) = submit(&s, &table_job(), None).await;
    wait_job(&s, k["id"].as_str().unwrap(), LONG, status_is("succeeded")).await;
    // A queued job is cancelled at once; a finished one cannot be.
    let r = client()
        .post(s.url(&format!("/v1/jobs/{}/cancel", k["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 409);
}

#[tokio::test(flavor = "multi_thread")]
async fn reads_answer_while_every_worker_is_busy() {
    let s = Server::start(1, &[]);
    let (_, a) = submit(&s, &slow_job("busy 1"), None).await;
    let (_, b) = submit(&s, &slow_job("busy 2"), None).await;
    let a = a["id"].as_str().unwrap().to_string();
    wait_job(&s, &a, LONG, planning).await;
    let c = reqwest::Client::builder()
        .timeout(Duration::from_secs(2))
        .build()
        .unwrap();
    for _ in 0..20 {
        let r = c
            .get(s.url("/healthz"))
            .send()
            .await
            .expect("healthz answers");
        assert_eq!(r.status().as_u16(), 200);
        let r = c
            .get(s.url(&format!("/v1/jobs/{a}")))
            .send()
            .await
            .expect("job read answers");
        assert_eq!(r.status().as_u16(), 200);
        let v: serde_json::Value = r.json().await.unwrap();
        assert_eq!(v["status"], "running");
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    let (_, bv) = get_json(&s, &format!("/v1/jobs/{}", b["id"].as_str().unwrap())).await;
    assert_eq!(bv["status"], "queued", "one worker: the second job waits");
}

#[tokio::test(flavor = "multi_thread")]
async fn sigterm_gives_the_running_job_back_to_the_queue() {
    let mut s = Server::start(1, &[]);
    let (_, j) = submit(&s, &slow_job("shut down"), None).await;
    let id = j["id"].as_str().unwrap().to_string();
    wait_job(&s, &id, LONG, planning).await;
    let status = s.terminate();
    assert!(status.success(), "clean exit on SIGTERM: {status:?}");
    // Given back, not failed: after the restart it plans again and the interrupted attempt is
    // not counted.
    s.restart();
    let v = wait_job(&s, &id, LONG, status_is("succeeded")).await;
    assert_eq!(v["attempts"], 1, "{v}");
}

/// A mold stored by a version before the `mold_geometry` migration (its geometry columns
/// null) gets its bounding box, area and reoriented count from its stored bytes at the next
/// start; nothing else in its row changes.
#[tokio::test(flavor = "multi_thread")]
async fn a_mold_stored_without_its_geometry_gets_it_at_the_next_start() {
    let mut s = Server::start(1, &[]);
    let r = client()
        .post(s.url("/v1/molds?format=stl&unit=cm&name=old"))
        .body(ascii_stl(
            &table_tris(3)
                .iter()
                .map(|t| t.map(|p| p.map(|x| x * 100.0)))
                .collect::<Vec<_>>(),
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let uploaded: serde_json::Value = r.json().await.unwrap();
    let id = uploaded["id"].as_str().unwrap().to_string();
    s.kill9();
    {
        let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", s.db_path().display()))
            .await
            .unwrap();
        sqlx::query(
            "UPDATE molds SET bounds_min_x = NULL, bounds_min_y = NULL, bounds_min_z = NULL, \
             bounds_max_x = NULL, bounds_max_y = NULL, bounds_max_z = NULL, area_m2 = NULL, \
             reoriented_triangles = NULL",
        )
        .execute(&pool)
        .await
        .unwrap();
        pool.close().await;
    }
    s.restart();
    let (code, got) = get_json(&s, &format!("/v1/molds/{id}")).await;
    assert_eq!(code, 200);
    assert_eq!(got, uploaded, "the row as it was uploaded");
    assert!(
        (got["area_m2"].as_f64().unwrap() - 1.44).abs() < 1e-9,
        "{got}"
    );
    assert!(
        (got["bounds_max_m"][0].as_f64().unwrap() - 0.9).abs() < 1e-9,
        "{got}"
    );

    // A mold that no longer reads under the limits of the next start (at most 4 triangles, it
    // has 18) keeps its nulls; the server starts, and the mold is still there.
    s.kill9();
    {
        let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", s.db_path().display()))
            .await
            .unwrap();
        sqlx::query("UPDATE molds SET area_m2 = NULL, reoriented_triangles = NULL")
            .execute(&pool)
            .await
            .unwrap();
        pool.close().await;
    }
    s.set_env("LAYUP_MAX_MOLD_TRIANGLES", "4");
    s.restart();
    let (code, got) = get_json(&s, &format!("/v1/molds/{id}")).await;
    assert_eq!(code, 200);
    assert_eq!(
        got["reoriented_triangles"],
        serde_json::Value::Null,
        "{got}"
    );
    assert_eq!(got["triangles"], 18);
}
