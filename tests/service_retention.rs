//! Deleting what the service stores (black box over REST and gRPC): a finished job with its
//! plan, decisions and executions; one execution (a stream still open on it starts again from
//! the plan); an uploaded mold only when no job names it; nothing else is touched.

mod support;

use std::time::Duration;

use layup::service::proto;
use serde_json::{Value, json};
use support::*;

const LONG: Duration = Duration::from_secs(120);

async fn delete(s: &Server, path: &str) -> (u16, Value) {
    let r = client().delete(s.url(path)).send().await.unwrap();
    let code = r.status().as_u16();
    (code, r.json().await.unwrap_or(Value::Null))
}

async fn observe(s: &Server, id: &str, execution: &str, seq: u64, droop: f64) -> Value {
    let r = client()
        .post(s.url(&format!("/v1/jobs/{id}/observations")))
        .json(
            &json!({"stage": 1, "sequence": seq, "execution_id": execution,
                       "measured": [{"name": "droop", "value": droop}]}),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    r.json().await.unwrap()
}

fn archived_droop(d: &proto::Decision) -> f64 {
    d.errors
        .iter()
        .find(|e| e.name == "droop")
        .unwrap()
        .archived
}

#[tokio::test(flavor = "multi_thread")]
async fn finished_jobs_executions_and_unused_molds_can_be_deleted() {
    let s = Server::start(1, &[]);
    // A mold uploaded and a job planned on it, and a job planned on the inline table.
    let stl = ascii_stl(&table_tris(2));
    let r = client()
        .post(s.url("/v1/molds?format=stl&unit=m&name=table"))
        .body(stl)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let mold: Value = r.json().await.unwrap();
    let mold_id = mold["id"].as_str().unwrap().to_string();
    let mut on_mold = table_job();
    on_mold["mold"] = json!({"id": mold_id});
    let (_, a) = submit(&s, &on_mold, Some("key-a")).await;
    let a = a["id"].as_str().unwrap().to_string();
    let (_, b) = submit(&s, &table_job(), None).await;
    let b = b["id"].as_str().unwrap().to_string();
    wait_job(&s, &a, LONG, status_is("succeeded")).await;
    wait_job(&s, &b, LONG, status_is("succeeded")).await;

    // A mold a job names is not deleted.
    let (code, e) = delete(&s, &format!("/v1/molds/{mold_id}")).await;
    assert_eq!((code, &e["error"]), (409, &json!("mold_in_use")), "{e}");
    assert!(e["detail"].as_str().unwrap().contains(&a), "{e}");

    // Two executions of job b, one corrected at stage 1.
    let (_, plan) = get_json(&s, &format!("/v1/jobs/{b}/plan")).await;
    let droop = plan["stages"][1]["constraints"]["droop"]["value"]
        .as_f64()
        .unwrap();
    let first = observe(&s, &b, "ply-1", 1, droop + 0.03).await;
    assert_eq!(first["decision"], "correct", "{first}");
    observe(&s, &b, "ply-1", 2, droop + 0.03).await;
    observe(&s, &b, "ply-2", 3, droop).await;

    // A stream open on ply-1 (its session has taken up the corrected stage 1).
    let mut g = s.grpc_client().await;
    let (feed, rx) = tokio::sync::mpsc::channel(4);
    let mut stream = g
        .monitor(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    let in_ply1 = |seq: u64| proto::Observation {
        job_id: b.clone(),
        execution_id: "ply-1".into(),
        stage: 1,
        sequence: seq,
        measured: vec![proto::MeasuredConstraint {
            name: "droop".into(),
            value: droop + 0.03,
        }],
        ..Default::default()
    };
    feed.send(in_ply1(4)).await.unwrap();
    let before = stream.message().await.unwrap().unwrap();
    assert!(
        (archived_droop(&before) - droop).abs() > 1e-6,
        "ply-1 is judged on its corrected stage 1"
    );

    // Deleting ply-1: its session and decisions go, ply-2 and the job stay.
    let (code, v) = delete(&s, &format!("/v1/jobs/{b}/executions/ply-1")).await;
    assert_eq!(code, 200, "{v}");
    assert_eq!(
        (&v["deleted"], &v["id"], &v["job_id"], &v["decisions"]),
        (&json!("execution"), &json!("ply-1"), &json!(b), &json!(3)),
        "{v}"
    );
    let (code, _) = get_json(&s, &format!("/v1/jobs/{b}/executions/ply-1")).await;
    assert_eq!(code, 404);
    let (code, _) = delete(&s, &format!("/v1/jobs/{b}/executions/ply-1")).await;
    assert_eq!(code, 404, "deleted once");
    let (_, hist) = get_json(&s, &format!("/v1/jobs/{b}/decisions")).await;
    let seqs: Vec<i64> = hist["decisions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["sequence"].as_i64().unwrap())
        .collect();
    assert_eq!(seqs, vec![3], "only ply-2's decision is left: {hist}");
    // The open stream's next observation starts from the plan again: against the plan's droop
    // it is corrected, as ply-1's first observation was.
    feed.send(in_ply1(5)).await.unwrap();
    let after = stream.message().await.unwrap().unwrap();
    assert_eq!(archived_droop(&after), droop, "{}", after.reason);
    assert_eq!(
        after.case,
        proto::DecisionCase::Correct as i32,
        "{}",
        after.reason
    );
    drop(feed);
    assert!(stream.message().await.unwrap().is_none());
    let (_, one) = get_json(&s, &format!("/v1/jobs/{b}/executions/ply-1")).await;
    assert_eq!(one["observations"], 1, "{one}");

    // A queued or running job is not deleted; an unknown one is 404.
    let (_, slow) = submit(&s, &slow_job("slow"), None).await;
    let slow = slow["id"].as_str().unwrap().to_string();
    let (code, e) = delete(&s, &format!("/v1/jobs/{slow}")).await;
    assert_eq!((code, &e["error"]), (409, &json!("job_active")), "{e}");
    let refused = g
        .delete_job(proto::DeleteJobRequest {
            job_id: slow.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(
        refused.code(),
        tonic::Code::FailedPrecondition,
        "{refused:?}"
    );
    assert!(refused.message().contains("CancelJob"), "{refused:?}");
    client()
        .post(s.url(&format!("/v1/jobs/{slow}/cancel")))
        .send()
        .await
        .unwrap();
    wait_job(&s, &slow, LONG, status_is("cancelled")).await;
    let (code, _) = delete(&s, "/v1/jobs/no-such-job").await;
    assert_eq!(code, 404);

    // Job b goes with its plan, decisions (ply-2's, ply-1's new one, the plain stream's) and
    // executions; job a and the mold stay. A stream open on it when it goes is told so.
    let (feed, rx) = tokio::sync::mpsc::channel(4);
    let mut open = g
        .monitor(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    let plain = |seq: u64| proto::Observation {
        execution_id: String::new(),
        ..in_ply1(seq)
    };
    feed.send(plain(6)).await.unwrap();
    let d = open.message().await.unwrap().unwrap();
    assert_ne!(d.case, proto::DecisionCase::Rejected as i32, "{}", d.reason);
    let (code, v) = delete(&s, &format!("/v1/jobs/{b}")).await;
    assert_eq!(code, 200, "{v}");
    assert_eq!(
        (&v["decisions"], &v["executions"]),
        (&json!(3), &json!(2)),
        "{v}"
    );
    for p in [
        "",
        "/plan",
        "/decisions",
        "/executions",
        "/executions/ply-2",
    ] {
        let (code, _) = get_json(&s, &format!("/v1/jobs/{b}{p}")).await;
        assert_eq!(code, 404, "/v1/jobs/{b}{p} after deletion");
    }
    feed.send(plain(7)).await.unwrap();
    let d = open.message().await.unwrap().unwrap();
    assert_eq!(d.case, proto::DecisionCase::Rejected as i32, "{}", d.reason);
    assert_eq!(d.reason, format!("no job `{b}`"));
    drop(feed);
    let (code, _) = get_json(&s, &format!("/v1/jobs/{a}/plan")).await;
    assert_eq!(code, 200);
    // A cancelled job, over gRPC: gone for both front ends; deleted once.
    let gone = g
        .delete_job(proto::DeleteJobRequest {
            job_id: slow.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (gone.job_id.as_str(), gone.decisions, gone.executions),
        (slow.as_str(), 0, 0)
    );
    let (code, _) = get_json(&s, &format!("/v1/jobs/{slow}")).await;
    assert_eq!(code, 404, "a cancelled job deleted over gRPC");
    for id in [slow.clone(), "no-such-job".into()] {
        let e = g
            .delete_job(proto::DeleteJobRequest { job_id: id })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound, "{e:?}");
    }
    let e = g
        .delete_job(proto::DeleteJobRequest::default())
        .await
        .unwrap_err();
    assert_eq!(
        (e.code(), e.message()),
        (tonic::Code::InvalidArgument, "job_id: required")
    );
    let (_, list) = get_json(&s, "/v1/jobs").await;
    let ids: Vec<&str> = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, vec![a.as_str()]);

    // With its job gone the mold can go; a job naming it afterwards is refused at submit.
    let (code, e) = delete(&s, &format!("/v1/molds/{mold_id}")).await;
    assert_eq!(code, 409, "job a still names it: {e}");
    let (code, _) = delete(&s, &format!("/v1/jobs/{a}")).await;
    assert_eq!(code, 200);
    let (code, v) = delete(&s, &format!("/v1/molds/{mold_id}")).await;
    assert_eq!((code, &v["deleted"]), (200, &json!("mold")), "{v}");
    let (code, _) = get_json(&s, &format!("/v1/molds/{mold_id}")).await;
    assert_eq!(code, 404);
    let (code, e) = submit(&s, &on_mold, None).await;
    assert_eq!(code, 422, "{e}");
    assert_eq!(e["field"], "mold.id", "{e}");
    // The idempotency key of a deleted job is free again: a new job, not the deleted one.
    let (code, again) = submit(&s, &table_job(), Some("key-a")).await;
    assert_eq!(code, 202, "{again}");
    assert_ne!(again["id"], json!(a));
}

#[tokio::test(flavor = "multi_thread")]
async fn batches_are_listed_cancelled_and_deleted_whole() {
    let s = Server::start(1, &[]);
    let post = |body: Value| {
        let url = s.url("/v1/batches");
        async move {
            let r = client().post(url).json(&body).send().await.unwrap();
            assert_eq!(r.status().as_u16(), 202);
            r.json::<Value>().await.unwrap()
        }
    };
    let quick = post(json!({"name": "quick", "jobs": [table_job(), table_job()]})).await;
    let quick_id = quick["id"].as_str().unwrap().to_string();
    for j in quick["jobs"].as_array().unwrap() {
        wait_job(&s, j["id"].as_str().unwrap(), LONG, status_is("succeeded")).await;
    }
    // One worker: the first slow job runs, the others wait in the queue.
    let slow =
        post(json!({"name": "slow", "jobs": [slow_job("s0"), slow_job("s1"), slow_job("s2")]}))
            .await;
    let slow_id = slow["id"].as_str().unwrap().to_string();
    let t = std::time::Instant::now();
    loop {
        let (_, b) = get_json(&s, &format!("/v1/batches/{slow_id}")).await;
        if b["counts"]["running"] == 1 {
            assert_eq!(b["counts"]["queued"], 2, "{b}");
            break;
        }
        assert!(t.elapsed() < LONG, "no slow job started: {b}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    // Listed newest first, a page at a time, with their counts.
    let (code, page) = get_json(&s, "/v1/batches?limit=1").await;
    assert_eq!(code, 200, "{page}");
    assert_eq!(page["batches"][0]["id"], json!(slow_id), "{page}");
    assert_eq!(page["batches"][0]["total"], 3);
    assert_eq!(page["batches"][0]["finished"], false);
    let cursor = page["next_cursor"].as_str().unwrap();
    let (_, page2) = get_json(&s, &format!("/v1/batches?limit=1&cursor={cursor}")).await;
    assert_eq!(page2["batches"][0]["id"], json!(quick_id), "{page2}");
    assert_eq!(page2["batches"][0]["counts"]["succeeded"], 2);
    let cursor = page2["next_cursor"].as_str().unwrap();
    let (_, page3) = get_json(&s, &format!("/v1/batches?limit=1&cursor={cursor}")).await;
    assert_eq!(page3["batches"], json!([]), "{page3}");
    assert!(page3.get("next_cursor").is_none());
    let (code, e) = get_json(&s, "/v1/batches?limit=0").await;
    assert_eq!((code, &e["field"]), (400, &json!("limit")));
    let (code, all) = get_json(&s, "/v1/batches?cursor=").await;
    assert_eq!(code, 200, "an empty cursor is the first page: {all}");
    assert_eq!(all["batches"].as_array().unwrap().len(), 2);
    let (code, e) = get_json(&s, "/v1/batches?cursor=nonsense").await;
    assert_eq!((code, &e["field"]), (400, &json!("cursor")));

    // A batch with jobs unfinished is not deleted; cancelled, it is.
    let (code, e) = delete(&s, &format!("/v1/batches/{slow_id}")).await;
    assert_eq!((code, &e["error"]), (409, &json!("batch_active")), "{e}");
    let r = client()
        .post(s.url(&format!("/v1/batches/{slow_id}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let v: Value = r.json().await.unwrap();
    assert_eq!(
        v["counts"]["queued"], 0,
        "queued jobs cancelled at once: {v}"
    );
    for j in slow["jobs"].as_array().unwrap() {
        wait_job(&s, j["id"].as_str().unwrap(), LONG, status_is("cancelled")).await;
    }
    let (code, v) = delete(&s, &format!("/v1/batches/{slow_id}")).await;
    assert_eq!(code, 200, "{v}");
    assert_eq!(
        (&v["deleted"], &v["jobs"]),
        (&json!("batch"), &json!(3)),
        "{v}"
    );
    let (code, _) = get_json(&s, &format!("/v1/batches/{slow_id}")).await;
    assert_eq!(code, 404);
    for j in slow["jobs"].as_array().unwrap() {
        let (code, _) = get_json(&s, &format!("/v1/jobs/{}", j["id"].as_str().unwrap())).await;
        assert_eq!(code, 404);
    }
    // The other batch and its plans are untouched; cancelling a finished batch changes nothing.
    let r = client()
        .post(s.url(&format!("/v1/batches/{quick_id}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["counts"]["succeeded"], 2, "{v}");
    let job = quick["jobs"][0]["id"].as_str().unwrap();
    let (code, _) = get_json(&s, &format!("/v1/jobs/{job}/plan")).await;
    assert_eq!(code, 200);
    let (code, _) = delete(&s, "/v1/batches/no-such-batch").await;
    assert_eq!(code, 404);
    let r = client()
        .post(s.url("/v1/batches/no-such-batch/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 404);
}

/// A job kept out of automatic retention: `?keep=true` at submit, `keep` in a batch, gRPC's
/// `keep`, and `PUT` / `DELETE /v1/jobs/{id}/keep` later; the job views say so; an unknown job
/// is 404; an explicit delete still deletes a kept job.
#[tokio::test(flavor = "multi_thread")]
async fn jobs_are_kept_out_of_retention_and_given_back() {
    let s = Server::start(1, &[]);
    let c = client();
    let r = c
        .post(s.url("/v1/jobs?keep=true"))
        .json(&table_job())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let kept: Value = r.json().await.unwrap();
    assert_eq!(kept["keep"], true, "{kept}");
    let (_, plain) = submit(&s, &table_job(), None).await;
    assert_eq!(plain["keep"], false, "{plain}");
    let r = c
        .post(s.url("/v1/batches"))
        .json(&json!({"name": "kept family", "jobs": [table_job()], "keep": true}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let b: Value = r.json().await.unwrap();
    assert_eq!(b["jobs"][0]["keep"], true, "{b}");
    let mut g = s.grpc_client().await;
    let v = g
        .submit_job(proto::SubmitJobRequest {
            job_json: table_job().to_string(),
            idempotency_key: String::new(),
            priority: 0,
            keep: true,
        })
        .await
        .unwrap()
        .into_inner();
    assert!(v.keep);

    let id = plain["id"].as_str().unwrap();
    let r = c
        .put(s.url(&format!("/v1/jobs/{id}/keep")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_eq!(r.json::<Value>().await.unwrap()["keep"], true);
    let (_, got) = get_json(&s, &format!("/v1/jobs/{id}")).await;
    assert_eq!(got["keep"], true);
    let (code, _) = delete(&s, &format!("/v1/jobs/{id}/keep")).await;
    assert_eq!(code, 200);
    let (_, got) = get_json(&s, &format!("/v1/jobs/{id}")).await;
    assert_eq!(got["keep"], false);
    let got = g
        .get_job(proto::GetJobRequest {
            job_id: id.to_string(),
        })
        .await
        .unwrap()
        .into_inner();
    assert!(!got.keep);
    let r = c.put(s.url("/v1/jobs/nope/keep")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 404);
    let (code, e) = delete(&s, "/v1/jobs/nope/keep").await;
    assert_eq!((code, &e["error"]), (404, &json!("not_found")), "{e}");

    // Kept, and deleted on request once finished.
    let kid = kept["id"].as_str().unwrap().to_string();
    wait_job(&s, &kid, LONG, status_is("succeeded")).await;
    let (code, _) = delete(&s, &format!("/v1/jobs/{kid}")).await;
    assert_eq!(code, 200);
    let (code, _) = get_json(&s, &format!("/v1/jobs/{kid}")).await;
    assert_eq!(code, 404);
}
