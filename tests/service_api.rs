//! Black-box tests of `layup serve` over REST and gRPC: submit → watch → plan (REST = gRPC),
//! idempotency, bad input refused with the field named and nothing stored lost, auth roles,
//! batches, uploaded molds, health and reflection, monitoring decisions.

mod support;

use std::time::Duration;

use layup::service::proto;
use serde_json::{Value, json};
use support::*;
use tonic::Code;

const LONG: Duration = Duration::from_secs(120);

fn flat(m: &Value) -> Vec<f64> {
    m.as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
        .collect()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[tokio::test(flavor = "multi_thread")]
async fn submit_watch_and_the_plan_over_rest_equals_grpc() {
    let s = Server::start(2, &[]);
    // With home angles (the arms upright): the approach and the retreat travel too.
    let mut doc = slow_job("watched");
    let upright = {
        let h = std::f64::consts::FRAC_PI_2;
        serde_json::json!([0.0, -h, 0.0, -h, 0.0, 0.0])
    };
    for r in doc["robots"].as_array_mut().unwrap() {
        r["home_joints"] = upright.clone();
    }
    let (code, job) = submit(&s, &doc, None).await;
    assert_eq!(code, 202, "{job}");
    assert_eq!(job["status"], "queued");
    let id = job["id"].as_str().unwrap().to_string();

    // Watch over gRPC until the job ends.
    let mut c = s.grpc_client().await;
    let mut stream = c
        .watch_job(proto::WatchJobRequest { job_id: id.clone() })
        .await
        .unwrap()
        .into_inner();
    let mut events = Vec::new();
    while let Some(e) = tokio::time::timeout(LONG, stream.message())
        .await
        .expect("an event within the timeout")
        .unwrap()
    {
        let terminal = e.terminal;
        events.push(e);
        if terminal {
            break;
        }
    }
    let last = events.last().unwrap().job.clone().unwrap();
    assert_eq!(last.status, proto::JobStatus::Succeeded as i32, "{last:?}");
    assert!(events.last().unwrap().terminal);
    // Progress was reported while it ran, per stage, never going backwards.
    let progress: Vec<&proto::Progress> = events
        .iter()
        .filter_map(|e| e.job.as_ref())
        .filter(|j| j.status == proto::JobStatus::Running as i32)
        .filter_map(|j| j.progress.as_ref())
        .filter(|p| p.states_total > 0)
        .collect();
    assert!(!progress.is_empty(), "no progress event: {events:?}");
    assert!(
        progress
            .windows(2)
            .all(|w| w[0].states_done <= w[1].states_done)
    );
    assert_eq!(progress[0].per_stage.len(), 3);
    assert!(
        last.progress
            .as_ref()
            .unwrap()
            .per_stage
            .iter()
            .all(|p| p.solved >= 1),
        "every stage solved at least one state: {last:?}"
    );

    // The plan over REST and over gRPC.
    let (code, rest) = get_json(&s, &format!("/v1/jobs/{id}/plan")).await;
    assert_eq!(code, 200);
    let grpc = c
        .get_plan(proto::GetPlanRequest { job_id: id.clone() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(grpc.job_id, id);
    assert_eq!(f(&rest["total_time_s"]), grpc.total_time_s);
    assert_eq!(f(&rest["planning_seconds"]), grpc.planning_seconds);
    let counts = grpc.counts.as_ref().unwrap();
    assert_eq!(
        rest["counts"]["states_solved"].as_u64().unwrap(),
        counts.states_solved
    );
    assert_eq!(
        rest["counts"]["fem_solves"].as_u64().unwrap(),
        counts.fem_solves
    );
    let stages = rest["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 3);
    assert_eq!(grpc.stages.len(), stages.len());
    for (r, g) in stages.iter().zip(&grpc.stages) {
        assert_eq!(r["stage"].as_u64().unwrap(), g.stage as u64);
        assert_eq!(f(&r["transition_time_s"]), g.transition_time_s);
        assert_eq!(f(&r["elastic_energy_j"]), g.elastic_energy_j);
        let rg = r["grasps"].as_array().unwrap();
        assert_eq!(rg.len(), g.grasps.len());
        for (a, b) in rg.iter().zip(&g.grasps) {
            assert_eq!(a["robot"].as_u64().unwrap(), b.robot as u64);
            assert_eq!(f(&a["boundary_s_m"]), b.boundary_s_m);
            assert_eq!(f(&a["boundary_point"][0]), b.boundary_u_m);
            assert_eq!(f(&a["boundary_point"][1]), b.boundary_v_m);
            let tcp = b.tcp.as_ref().unwrap();
            let p = tcp.position.as_ref().unwrap();
            assert_eq!(
                [p.x, p.y, p.z].to_vec(),
                a["position"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(f)
                    .collect::<Vec<_>>()
            );
            assert_eq!(flat(&a["rotation"]), tcp.rotation);
            assert_eq!(
                a["joints"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(f)
                    .collect::<Vec<_>>(),
                b.joints_rad
            );
            let rf = b.reaction_force_n.as_ref().unwrap();
            assert_eq!(f(&a["reaction_force_n"][2]), rf.z);
        }
        for (a, b) in rg.iter().zip(&g.grasps) {
            assert_eq!(a["move_kind"].as_str().unwrap_or_default(), b.move_kind);
            assert_eq!(a["move_arm_clearance_m"].as_f64(), b.move_arm_clearance_m);
        }
        if g.stage == 0 {
            assert!(g.grasps.iter().all(|x| x.move_kind == "home"), "{g:?}");
        }
        let rc = r["constraints"].as_object().unwrap();
        assert_eq!(rc.len(), 8);
        assert_eq!(g.constraints.len(), 8);
        for c in &g.constraints {
            let v = &rc[&c.name];
            assert_eq!(f(&v["limit"]), c.limit, "{}", c.name);
            assert_eq!(v["satisfied"].as_bool().unwrap(), c.satisfied);
            assert_eq!(v["value"].as_f64(), c.value, "{}", c.name);
            assert!(c.satisfied, "a plan's constraints hold: {c:?}");
        }
    }

    let retreat = rest["retreat"].as_array().unwrap();
    assert_eq!(retreat.len(), 2);
    assert_eq!(grpc.retreat.len(), 2);
    for (a, b) in retreat.iter().zip(&grpc.retreat) {
        assert_eq!(a["robot"].as_u64().unwrap(), b.robot as u64);
        let joints: Vec<f64> = a["joints"].as_array().unwrap().iter().map(f).collect();
        assert_eq!(joints, b.joints_rad);
        assert_eq!(a["arm_clearance_m"].as_f64(), b.arm_clearance_m);
        assert_eq!(
            a["arm_clearance_to"].as_str().unwrap_or_default(),
            b.arm_clearance_to
        );
        assert_eq!(f(&a["time_s"]), b.time_s);
        assert!(b.time_s > 0.0);
    }
    for (k, g) in [
        ("approach_time_s", grpc.approach_time_s),
        ("retreat_time_s", grpc.retreat_time_s),
        ("cycle_time_s", grpc.cycle_time_s),
    ] {
        assert_eq!(rest[k].as_f64(), g, "{k}");
    }
    assert!(
        (grpc.cycle_time_s.unwrap()
            - grpc.approach_time_s.unwrap()
            - grpc.total_time_s
            - grpc.retreat_time_s.unwrap())
        .abs()
            < 1e-12
    );

    // The stages as commands, with the predicted sheet, match the archive over REST.
    let mut cmds = c
        .stream_stages(proto::StreamStagesRequest {
            job_id: id.clone(),
            from_stage: 1,
            include_sheet: true,
        })
        .await
        .unwrap()
        .into_inner();
    let mut got = Vec::new();
    while let Some(cmd) = cmds.message().await.unwrap() {
        got.push(cmd);
    }
    assert_eq!(got.len(), 2);
    assert_eq!(got[0].stage.as_ref().unwrap().stage, 1);
    let (code, st1) = get_json(&s, &format!("/v1/jobs/{id}/stages/1")).await;
    assert_eq!(code, 200);
    assert_eq!(
        got[0].predicted_sheet.as_ref().unwrap().vertices,
        flat(&st1["stage"]["vertices"])
    );
    // The OBJ of the same stage has one `v` line per vertex and one `f` per triangle.
    let obj = get_obj_text(&s, &format!("/v1/jobs/{id}/stages/1/sheet.obj")).await;
    let nv = st1["stage"]["vertices"].as_array().unwrap().len();
    let nt = st1["mesh"]["triangles"].as_array().unwrap().len();
    assert_eq!(obj.lines().filter(|l| l.starts_with("v ")).count(), nv);
    assert_eq!(obj.lines().filter(|l| l.starts_with("f ")).count(), nt);
    let e = c
        .stream_stages(proto::StreamStagesRequest {
            job_id: id.clone(),
            from_stage: 3,
            include_sheet: false,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("from_stage"));
}

#[tokio::test(flavor = "multi_thread")]
async fn idempotent_resubmit_returns_the_same_job() {
    let s = Server::start(1, &[]);
    let job = table_job();
    let (c1, a) = submit(&s, &job, Some("order-4711")).await;
    let (c2, b) = submit(&s, &job, Some("order-4711")).await;
    assert_eq!((c1, c2), (202, 200));
    assert_eq!(a["id"], b["id"]);
    let mut other = job.clone();
    other["name"] = json!("another body");
    let (c3, e) = submit(&s, &other, Some("order-4711")).await;
    assert_eq!(c3, 409, "{e}");
    assert_eq!(e["field"], "Idempotency-Key");
    assert!(e["detail"].as_str().unwrap().contains("body"), "{e}");
    // The same body with another priority or exhaustive is another request too (409, naming
    // what differs); `keep` is not compared (it changes later through PUT / DELETE …/keep).
    for (query, differs) in [
        ("priority=7", "priority"),
        ("exhaustive=true", "exhaustive"),
    ] {
        let r = client()
            .post(s.url(&format!("/v1/jobs?{query}")))
            .header("Idempotency-Key", "order-4711")
            .json(&job)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 409, "{query}");
        let e: Value = r.json().await.unwrap();
        assert!(e["detail"].as_str().unwrap().contains(differs), "{e}");
    }
    let r = client()
        .post(s.url("/v1/jobs?keep=true"))
        .header("Idempotency-Key", "order-4711")
        .json(&job)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    // gRPC with the same key: the same job again.
    let mut c = s.grpc_client().await;
    let g = c
        .submit_job(proto::SubmitJobRequest {
            job_json: job.to_string(),
            idempotency_key: "order-4711".into(),
            priority: 0,
            keep: false,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(g.id, a["id"].as_str().unwrap());
    let e = c
        .submit_job(proto::SubmitJobRequest {
            job_json: job.to_string(),
            idempotency_key: "order-4711".into(),
            priority: -3,
            keep: false,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("priority"), "{e:?}");
    let (_, list) = get_json(&s, "/v1/jobs").await;
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);
}

async fn post_raw(s: &Server, path: &str, body: Vec<u8>) -> (u16, Value) {
    let resp = client()
        .post(s.url(path))
        .header("content-type", "application/json")
        .body(body)
        .send()
        .await
        .unwrap();
    let code = resp.status().as_u16();
    (code, resp.json().await.expect("JSON error body"))
}

#[tokio::test(flavor = "multi_thread")]
async fn bad_input_is_refused_naming_the_field_and_nothing_stored_is_lost() {
    let s = Server::start(
        1,
        &[
            ("LAYUP_MAX_MOLD_TRIANGLES", "8"),
            ("LAYUP_BODY_LIMIT_BYTES", "65536"),
        ],
    );
    let (code, good) = submit(&s, &table_job(), None).await;
    assert_eq!(code, 202);
    let id = good["id"].as_str().unwrap();
    wait_job(&s, id, LONG, status_is("succeeded")).await;
    let (_, plan_before) = get_json(&s, &format!("/v1/jobs/{id}/plan")).await;
    let (_, list_before) = get_json(&s, "/v1/jobs").await;

    // Not JSON.
    let (code, e) = post_raw(&s, "/v1/jobs", b"{\"mold\": ".to_vec()).await;
    assert_eq!(
        (code, e["error"].as_str()),
        (400, Some("invalid_json")),
        "{e}"
    );
    // NaN is not JSON either.
    let text = table_job()
        .to_string()
        .replace("\"thickness\":0.0003", "\"thickness\":NaN");
    assert!(text.contains("NaN"));
    let (code, e) = post_raw(&s, "/v1/jobs", text.into_bytes()).await;
    assert_eq!(code, 400, "{e}");
    // Wrong type.
    let mut j = table_job();
    j["material"]["thickness"] = json!("thin");
    let (code, e) = submit(&s, &j, None).await;
    assert_eq!(code, 422, "{e}");
    assert_eq!(e["field"], "material.thickness");
    // A value out of range.
    let mut j = table_job();
    j["material"]["bending_rigidity"] = json!(-1.0);
    let (code, e) = submit(&s, &j, None).await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("material.bending_rigidity")),
        "{e}"
    );
    // A membrane far too stiff for the ply's weight: E·h/(1 − ν²) = 1e13 Pa · 3 cm / 0.91
    // = 3.3e11 N/m, whose forces' round-off (ε · 0.9 m · 32 · 3.3e11 N/m = 2.1e-3 N) is 0.4 % of
    // the 0.53 N ply: no solve could settle it.
    let mut j = table_job();
    j["material"]["membrane"]["young"] = json!(1e13);
    j["material"]["thickness"] = json!(0.03);
    let (code, e) = submit(&s, &j, None).await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("material.membrane")),
        "{e}"
    );
    assert!(e["detail"].as_str().unwrap().contains("round-off"), "{e}");
    // An unknown mold id.
    let mut j = table_job();
    j["mold"] = json!({"id": "no-such-mold"});
    let (code, e) = submit(&s, &j, None).await;
    assert_eq!((code, e["field"].as_str()), (422, Some("mold.id")), "{e}");
    // A mold given in none of the three ways.
    let mut j = table_job();
    j["mold"] = json!({"path": "tool.stl"});
    let (code, e) = submit(&s, &j, None).await;
    assert_eq!((code, e["field"].as_str()), (422, Some("mold")), "{e}");
    assert!(e["detail"].as_str().unwrap().contains("vertices"), "{e}");
    // A mold file path on a server without a mold directory.
    let mut j = table_job();
    j["mold"] = json!({"file": "../../etc/passwd", "format": "stl"});
    let (code, e) = submit(&s, &j, None).await;
    assert_eq!((code, e["field"].as_str()), (422, Some("mold.file")), "{e}");
    // An inline mold over the triangle limit (8).
    let tris = table_tris(3);
    let mut j = table_job();
    j["mold"] = json!({
        "vertices": tris.iter().flatten().collect::<Vec<_>>(),
        "triangles": (0..tris.len()).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect::<Vec<_>>(),
    });
    let (code, e) = submit(&s, &j, None).await;
    assert_eq!(code, 422, "{e}");
    assert!(e["field"].as_str().unwrap().starts_with("mold"), "{e}");
    // An uploaded mesh over the triangle limit, and one over the body limit.
    let resp = client()
        .post(s.url("/v1/molds?format=stl&unit=m"))
        .body(ascii_stl(&table_tris(3)))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 422);
    let resp = client()
        .post(s.url("/v1/molds?format=stl"))
        .body(ascii_stl(&table_tris(40)))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 413);
    let e: Value = resp.json().await.unwrap();
    assert_eq!(e["error"], "body_too_large");
    // Unknown format and a bad query.
    let resp = client()
        .post(s.url("/v1/molds?format=dxf"))
        .body("x")
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 400);
    let (code, e) = get_json(&s, "/v1/jobs?limit=0").await;
    assert_eq!((code, e["field"].as_str()), (400, Some("limit")));
    let (code, _) = get_json(&s, "/v1/jobs?status=done").await;
    assert_eq!(code, 400);
    // gRPC: INVALID_ARGUMENT naming the field.
    let mut c = s.grpc_client().await;
    let mut j = table_job();
    j["ply"]["edge_length"] = json!(0.0);
    let err = c
        .submit_job(proto::SubmitJobRequest {
            job_json: j.to_string(),
            idempotency_key: String::new(),
            priority: 0,
            keep: false,
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument);
    assert!(
        err.message().contains("ply.edge_length"),
        "{}",
        err.message()
    );
    let err = c
        .get_job(proto::GetJobRequest {
            job_id: "nope".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::NotFound);

    // Nothing stored changed.
    let (_, list_after) = get_json(&s, "/v1/jobs").await;
    assert_eq!(list_before, list_after);
    let (_, plan_after) = get_json(&s, &format!("/v1/jobs/{id}/plan")).await;
    assert_eq!(plan_before, plan_after);
}

#[tokio::test(flavor = "multi_thread")]
async fn tokens_and_roles_on_rest_and_grpc() {
    let submitter = "submit-token-0123456789";
    let reader = "reader-token-0123456789";
    let cell = "cell-token-0123456789";
    let tokens = format!("{submitter}=submit+read,{reader}=read,{cell}=cell");
    let s = Server::start(1, &[("LAYUP_TOKENS", &tokens)]);
    let c = client();
    // With tokens the contract declares the bearer scheme on the API's operations.
    let (code, doc) = get_json(&s, "/openapi.json").await;
    assert_eq!(code, 200);
    assert_eq!(
        doc["paths"]["/v1/jobs"]["post"]["security"],
        json!([{"bearer": []}])
    );
    assert!(doc["components"]["securitySchemes"]["bearer"].is_object());
    let r = c.get(s.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 401);
    // The web page holds no data: it loads without a token (and sends the one typed into it).
    let r = c.get(s.url("/ui")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert!(r.text().await.unwrap().contains("Bearer"));
    let r = c
        .get(s.url("/v1/jobs"))
        .bearer_auth("wrong-token-0123456789")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 401);
    let r = c
        .post(s.url("/v1/jobs"))
        .bearer_auth(reader)
        .json(&table_job())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 403);
    let r = c
        .post(s.url("/v1/jobs"))
        .bearer_auth(submitter)
        .json(&table_job())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let r = c
        .get(s.url(&format!("/v1/jobs/{id}")))
        .bearer_auth(reader)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    // Deleting takes the role that stores: submit for jobs, cell for executions.
    for (token, path) in [
        (reader, format!("/v1/jobs/{id}")),
        (cell, format!("/v1/jobs/{id}")),
        (reader, format!("/v1/jobs/{id}/executions/ply-1")),
        (submitter, format!("/v1/jobs/{id}/executions/ply-1")),
        (reader, "/v1/molds/m".to_string()),
        (reader, format!("/v1/jobs/{id}/keep")),
        (cell, format!("/v1/jobs/{id}/keep")),
    ] {
        let r = c
            .delete(s.url(&path))
            .bearer_auth(token)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 403, "DELETE {path}");
    }
    let r = c
        .put(s.url(&format!("/v1/jobs/{id}/keep")))
        .bearer_auth(reader)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 403, "PUT keep takes the submit role");
    let r = c
        .put(s.url(&format!("/v1/jobs/{id}/keep")))
        .bearer_auth(submitter)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let r = c.get(s.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200);

    let mut g = s.grpc_client().await;
    let e = g
        .get_job(proto::GetJobRequest { job_id: id.clone() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    fn with<T>(token: &str, msg: T) -> tonic::Request<T> {
        let mut r = tonic::Request::new(msg);
        r.metadata_mut()
            .insert("authorization", format!("Bearer {token}").parse().unwrap());
        r
    }
    let j = g
        .get_job(with(reader, proto::GetJobRequest { job_id: id.clone() }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(j.id, id);
    let e = g
        .submit_job(with(
            reader,
            proto::SubmitJobRequest {
                job_json: table_job().to_string(),
                idempotency_key: String::new(),
                priority: 0,
                keep: false,
            },
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    let e = g
        .delete_job(with(reader, proto::DeleteJobRequest { job_id: id.clone() }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "a reader does not delete");
    let obs = tokio_stream::iter(vec![proto::Observation {
        job_id: id.clone(),
        ..Default::default()
    }]);
    let mut req = tonic::Request::new(obs);
    req.metadata_mut()
        .insert("authorization", format!("Bearer {reader}").parse().unwrap());
    let e = g.monitor(req).await.unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
}

/// The text of an OBJ the server sends (checks the status and the content type).
async fn get_obj_text(s: &Server, path: &str) -> String {
    let r = client().get(s.url(path)).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200, "{path}");
    assert_eq!(r.headers()["content-type"], "model/obj", "{path}");
    r.text().await.unwrap()
}

/// The vertices (m) and 0-based triangles of an OBJ the server sends.
async fn get_obj(s: &Server, path: &str) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    parse_obj(&get_obj_text(s, path).await)
}

/// The vertices (m) and 0-based triangles of OBJ text.
fn parse_obj(text: &str) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let nums = |l: &str| -> Vec<f64> {
        l.split_whitespace()
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect()
    };
    let v = text
        .lines()
        .filter(|l| l.starts_with("v "))
        .map(|l| {
            let n = nums(l);
            [n[0], n[1], n[2]]
        })
        .collect();
    let t = text
        .lines()
        .filter(|l| l.starts_with("f "))
        .map(|l| {
            let n = nums(l);
            [n[0], n[1], n[2]].map(|i| i as usize - 1)
        })
        .collect();
    (v, t)
}

/// Every vertex (m) lies on the example table, [−0.3, 0.9] m × [−0.3, 0.9] m at z = 0.
fn assert_on_table(v: &[[f64; 3]]) {
    for p in v {
        assert!(
            (-0.3 - 1e-9..=0.9 + 1e-9).contains(&p[0])
                && (-0.3 - 1e-9..=0.9 + 1e-9).contains(&p[1])
                && p[2].abs() < 1e-12,
            "{p:?} is not on the table in metres"
        );
    }
}

/// A job naming its mold by file: `mold.obj` reads the file from the mold directory (in
/// metres: the STL is in millimetres), and says 409 `mold_unavailable` once the file is gone.
#[tokio::test(flavor = "multi_thread")]
async fn a_job_mold_file_comes_back_as_obj_until_it_leaves_the_mold_dir() {
    let dir = tempfile::tempdir().unwrap();
    let stl = ascii_stl(
        &table_tris(3)
            .iter()
            .map(|t| t.map(|p| p.map(|x| x * 1000.0)))
            .collect::<Vec<_>>(),
    );
    let file = dir.path().join("table.stl");
    std::fs::write(&file, stl).unwrap();
    let s = Server::start(1, &[("LAYUP_MOLD_DIR", dir.path().to_str().unwrap())]);
    let mut job = table_job();
    job["mold"] = json!({"file": "table.stl", "unit": "mm"});
    let (code, got) = submit(&s, &job, None).await;
    assert_eq!(code, 202, "{got}");
    let id = got["id"].as_str().unwrap();
    let (v, t) = get_obj(&s, &format!("/v1/jobs/{id}/mold.obj")).await;
    assert_eq!(
        (v.len(), t.len()),
        (16, 18),
        "the 4 × 4 welded grid of 3 × 3 squares"
    );
    let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
        (lo.min(p[0]).min(p[1]), hi.max(p[0]).max(p[1]))
    });
    assert!(
        (lo + 0.3).abs() < 1e-9 && (hi - 0.9).abs() < 1e-9,
        "{lo} {hi}"
    );
    // A preview of at most 10 triangles: the 4 × 4 grid clustered onto a coarser one (within
    // the budget, still on the table, within its box), its first line saying so; a budget the
    // mesh keeps gives it whole; a budget out of range is refused naming it.
    let path = format!("/v1/jobs/{id}/mold.obj?max_triangles=10");
    let text = get_obj_text(&s, &path).await;
    let (pv, pt) = parse_obj(&text);
    assert!(!pt.is_empty() && pt.len() <= 10, "{} triangles", pt.len());
    assert!(pt.iter().flatten().all(|&i| i < pv.len()));
    assert_on_table(&pv);
    let head = text.lines().next().unwrap();
    assert!(
        head.contains("thinned from 18 to") && head.contains("metres"),
        "{head}"
    );
    let whole = get_obj(&s, &format!("/v1/jobs/{id}/mold.obj?max_triangles=18")).await;
    assert_eq!(whole, (v, t));
    for bad in ["0", "-3", "2000001", "abc"] {
        let (code, e) = get_json(&s, &format!("/v1/jobs/{id}/mold.obj?max_triangles={bad}")).await;
        assert_eq!(code, 400, "{bad}: {e}");
        assert!(e.to_string().contains("max_triangles"), "{bad}: {e}");
    }
    std::fs::remove_file(&file).unwrap();
    let (code, e) = get_json(&s, &format!("/v1/jobs/{id}/mold.obj")).await;
    assert_eq!(
        (code, &e["error"]),
        (409, &json!("mold_unavailable")),
        "{e}"
    );
    assert!(e["detail"].as_str().unwrap().contains("table.stl"), "{e}");
}

#[tokio::test(flavor = "multi_thread")]
async fn batches_molds_and_monitoring() {
    let s = Server::start(2, &[]);
    // Upload the table as an STL in millimetres and plan against it by id.
    let stl = ascii_stl(
        &table_tris(2)
            .iter()
            .map(|t| t.map(|p| p.map(|x| x * 1000.0)))
            .collect::<Vec<_>>(),
    );
    let r = client()
        .post(s.url("/v1/molds?format=stl&unit=mm&name=table"))
        .body(stl)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let mold: Value = r.json().await.unwrap();
    assert_eq!(mold["triangles"], 8);
    let mold_id = mold["id"].as_str().unwrap();
    let (code, got) = get_json(&s, &format!("/v1/molds/{mold_id}")).await;
    assert_eq!((code, &got["name"]), (200, &json!("table")));
    // Its geometry in metres (the table spans x, y in [-0.3, 0.9] m at z = 0: 1.44 m²).
    for (k, want) in [
        ("bounds_min_m", [-0.3, -0.3, 0.0]),
        ("bounds_max_m", [0.9, 0.9, 0.0]),
    ] {
        let got: Vec<f64> = serde_json::from_value(got[k].clone()).unwrap();
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-9, "{k}: {got:?}");
        }
    }
    assert!(
        (got["area_m2"].as_f64().unwrap() - 1.44).abs() < 1e-9,
        "{got}"
    );
    assert_eq!(got["reoriented_triangles"], 0);
    // Two of eight triangles wound downwards: turned, and the upload says so.
    let mut tris = table_tris(2);
    for t in [1, 6] {
        tris[t].swap(1, 2);
    }
    let r = client()
        .post(s.url("/v1/molds?format=stl&name=two-flipped"))
        .body(ascii_stl(&tris))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let flipped: Value = r.json().await.unwrap();
    assert_eq!(flipped["reoriented_triangles"], 2, "{flipped}");
    // Both molds back as OBJ in metres, as the planner reads them: the millimetre STL's 8
    // triangles on the 3 × 3 welded grid of the table, and the flipped one's triangles all
    // facing up again (normals computed here from the OBJ's own winding).
    let (v, t) = get_obj(&s, &format!("/v1/molds/{mold_id}/mesh.obj")).await;
    assert_eq!((v.len(), t.len()), (9, 8), "welded grid");
    assert_on_table(&v);
    let fid = flipped["id"].as_str().unwrap();
    let (v, t) = get_obj(&s, &format!("/v1/molds/{fid}/mesh.obj")).await;
    assert_eq!(t.len(), 8);
    for tri in &t {
        let [a, b, c] = tri.map(|i| v[i]);
        let nz = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        assert!(nz > 0.0, "triangle {tri:?} faces down");
    }
    for path in ["/v1/molds/nope/mesh.obj", "/v1/jobs/nope/mold.obj"] {
        let (code, e) = get_json(&s, path).await;
        assert_eq!(code, 404, "{path}: {e}");
    }
    // The uploaded mold thinned to a preview (4 triangles of its 8), or refused a bad budget.
    let (_, t4) = get_obj(&s, &format!("/v1/molds/{mold_id}/mesh.obj?max_triangles=4")).await;
    assert!(!t4.is_empty() && t4.len() <= 4, "{t4:?}");
    let (code, e) = get_json(&s, &format!("/v1/molds/{mold_id}/mesh.obj?max_triangles=0")).await;
    assert_eq!(code, 400, "{e}");
    let (_, list) = get_json(&s, "/v1/molds").await;
    let listed = list["molds"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["id"] == flipped["id"])
        .unwrap()
        .clone();
    assert_eq!(listed, flipped, "the list shows what the upload answered");
    // An upload retried with its Idempotency-Key is the same mold (200), not a copy; another
    // upload with that key is 409; without a key every upload is a mold of its own.
    let upload = |key: Option<&'static str>, name: &'static str, tris: Vec<[[f64; 3]; 3]>| {
        let mut r = client()
            .post(s.url(&format!("/v1/molds?format=stl&name={name}")))
            .body(ascii_stl(&tris));
        if let Some(k) = key {
            r = r.header("Idempotency-Key", k);
        }
        async move {
            let r = r.send().await.unwrap();
            (r.status().as_u16(), r.json::<Value>().await.unwrap())
        }
    };
    let (code, first) = upload(Some("mold-7"), "keyed", table_tris(2)).await;
    assert_eq!(code, 201, "{first}");
    let (code, again) = upload(Some("mold-7"), "keyed", table_tris(2)).await;
    assert_eq!((code, &again), (200, &first));
    let (code, e) = upload(Some("mold-7"), "keyed", table_tris(3)).await;
    assert_eq!(
        (code, &e["error"]),
        (409, &json!("idempotency_conflict")),
        "{e}"
    );
    let (code, e) = upload(Some("mold-7"), "renamed", table_tris(2)).await;
    assert_eq!(code, 409, "{e}");
    let (a, b) = (
        upload(None, "plain", table_tris(2)).await,
        upload(None, "plain", table_tris(2)).await,
    );
    assert_eq!((a.0, b.0), (201, 201));
    assert_ne!(a.1["id"], b.1["id"]);
    let (_, list) = get_json(&s, "/v1/molds").await;
    let keyed = list["molds"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["name"] == "keyed")
        .count();
    assert_eq!(keyed, 1);
    // Pages of two, newest first, cover the list exactly once.
    let all: Vec<Value> = list["molds"].as_array().unwrap().clone();
    assert_eq!(all.len(), 5, "table, two-flipped, keyed, plain, plain");
    assert!(list.get("next_cursor").is_none());
    let (mut seen, mut cursor) = (Vec::new(), String::new());
    loop {
        let (code, page) = get_json(&s, &format!("/v1/molds?limit=2&cursor={cursor}")).await;
        assert_eq!(code, 200, "{page}");
        seen.extend(page["molds"].as_array().unwrap().iter().cloned());
        match page["next_cursor"].as_str() {
            Some(c) => cursor = c.to_string(),
            None => break,
        }
    }
    assert_eq!(seen, all);
    for bad in ["limit=0", "limit=1001", "cursor=nope"] {
        let (code, e) = get_json(&s, &format!("/v1/molds?{bad}")).await;
        assert_eq!(code, 400, "{bad}: {e}");
    }

    let mut by_id = table_job();
    by_id["mold"] = json!({"id": mold_id});
    by_id["name"] = json!("table by mold id");
    let mut bad = table_job();
    bad["material"]["areal_density"] = json!(-0.3);
    let r = client()
        .post(s.url("/v1/batches"))
        .json(&json!({"name": "night", "jobs": [table_job(), bad]}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let e: Value = r.json().await.unwrap();
    assert_eq!(e["field"], "jobs[1].material.areal_density", "{e}");
    let (_, list) = get_json(&s, "/v1/jobs").await;
    assert_eq!(
        list["jobs"].as_array().unwrap().len(),
        0,
        "a refused batch stores nothing"
    );

    let r = client()
        .post(s.url("/v1/batches"))
        .json(&json!({"name": "night", "jobs": [table_job(), by_id], "priority": 5.0}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let b: Value = r.json().await.unwrap();
    let bid = b["id"].as_str().unwrap().to_string();
    assert_eq!(b["total"], 2);
    let t = std::time::Instant::now();
    let batch = loop {
        let (_, v) = get_json(&s, &format!("/v1/batches/{bid}")).await;
        if v["finished"] == true {
            break v;
        }
        assert!(t.elapsed() < LONG, "batch did not finish: {v}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(batch["counts"]["succeeded"], 2, "{batch}");
    // The priority written as 5.0 (JSON Schema's integer) is every job's priority 5.
    for j in batch["jobs"].as_array().unwrap() {
        assert_eq!(j["priority"], 5, "{j}");
    }

    // A job's mold.obj is the mold it was planned against: the uploaded one's mesh for the job
    // naming it by id, the inline table (its four corners, two triangles) for the other.
    for j in batch["jobs"].as_array().unwrap() {
        let (v, t) = get_obj(
            &s,
            &format!("/v1/jobs/{}/mold.obj", j["id"].as_str().unwrap()),
        )
        .await;
        if j["name"] == "table by mold id" {
            let by_mold = get_obj(&s, &format!("/v1/molds/{mold_id}/mesh.obj")).await;
            assert_eq!((&v, &t), (&by_mold.0, &by_mold.1));
        } else {
            let inline = &table_job()["mold"];
            let want: Vec<[f64; 3]> = serde_json::from_value(inline["vertices"].clone()).unwrap();
            assert_eq!(t.len(), inline["triangles"].as_array().unwrap().len());
            assert_eq!(v, want, "the inline vertices, in metres");
        }
    }

    // An MES retrying a batch POST with its Idempotency-Key gets the batch stored the first
    // time (200), not a second copy; the same key with another request is a conflict.
    let jobs_now = |list: &Value| list["jobs"].as_array().unwrap().len();
    let (_, before) = get_json(&s, "/v1/jobs?limit=100").await;
    let retry = json!({"name": "retried", "jobs": [table_job()]});
    let post = |body: String| {
        client()
            .post(s.url("/v1/batches"))
            .header("Idempotency-Key", "mes-night-42")
            .header("content-type", "application/json")
            .body(body)
    };
    let r = post(retry.to_string()).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let first: Value = r.json().await.unwrap();
    // The same request re-serialised with other spacing is the same request.
    let r = post(serde_json::to_string_pretty(&retry).unwrap())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let again: Value = r.json().await.unwrap();
    assert_eq!(again["id"], first["id"]);
    assert_eq!(again["total"], 1);
    let (_, after) = get_json(&s, "/v1/jobs?limit=100").await;
    assert_eq!(
        jobs_now(&after),
        jobs_now(&before) + 1,
        "one batch job stored"
    );
    let r = post(json!({"name": "other", "jobs": [table_job()]}).to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 409);
    let e: Value = r.json().await.unwrap();
    assert_eq!(e["field"], "Idempotency-Key", "{e}");
    let (_, after) = get_json(&s, "/v1/jobs?limit=100").await;
    assert_eq!(
        jobs_now(&after),
        jobs_now(&before) + 1,
        "a conflict stores nothing"
    );
    let (_, page) = get_json(&s, &format!("/v1/jobs?batch_id={bid}&limit=1")).await;
    assert_eq!(page["jobs"].as_array().unwrap().len(), 1);
    let cursor = page["next_cursor"].as_str().unwrap();
    let (_, page2) = get_json(
        &s,
        &format!("/v1/jobs?batch_id={bid}&limit=1&cursor={cursor}"),
    )
    .await;
    assert_eq!(page2["jobs"].as_array().unwrap().len(), 1);
    assert_ne!(page["jobs"][0]["id"], page2["jobs"][0]["id"]);

    // Monitoring from measured constraint values against the archive.
    let id = batch["jobs"][0]["id"].as_str().unwrap().to_string();
    let (_, plan) = get_json(&s, &format!("/v1/jobs/{id}/plan")).await;
    let droop = f(&plan["stages"][1]["constraints"]["droop"]["value"]);
    let limit = f(&plan["stages"][1]["constraints"]["droop"]["limit"]);
    let obs = |seq: u64, stage: u32, droop: f64| proto::Observation {
        job_id: id.clone(),
        stage,
        sequence: seq,
        measured: vec![proto::MeasuredConstraint {
            name: "droop".into(),
            value: droop,
        }],
        ..Default::default()
    };
    let mut g = s.grpc_client().await;
    let mut out = g
        .monitor(tokio_stream::iter(vec![
            obs(1, 1, droop),
            obs(2, 1, limit + 0.1),
            obs(3, 7, droop),
            obs(4, 1, droop),
            proto::Observation {
                job_id: "no-such-job".into(),
                ..obs(5, 1, droop)
            },
            obs(6, 1, droop),
        ]))
        .await
        .unwrap()
        .into_inner();
    let d1 = out.message().await.unwrap().unwrap();
    assert_eq!(d1.case, proto::DecisionCase::Continue as i32);
    assert_eq!(d1.sequence, 1);
    assert_eq!(d1.errors[0].error, 0.0);
    let d2 = out.message().await.unwrap().unwrap();
    assert_eq!(d2.case, proto::DecisionCase::Halt as i32);
    assert!(d2.reason.contains("droop"));
    assert!((d2.errors[0].error - (limit + 0.1 - droop)).abs() < 1e-12);
    // A bad observation is refused on the stream, naming the field; the stream goes on.
    let d3 = out.message().await.unwrap().unwrap();
    assert_eq!(d3.case, proto::DecisionCase::Rejected as i32);
    assert_eq!(d3.rejected_field, "stage");
    assert_eq!(d3.sequence, 3);
    assert!(d3.reason.contains("stage"), "{}", d3.reason);
    let d4 = out.message().await.unwrap().unwrap();
    assert_eq!(d4.case, proto::DecisionCase::Continue as i32);
    assert_eq!(d4.sequence, 4);
    // One stream monitors one job: an observation naming another is refused on it (stored with
    // the stream's job) and the stream goes on with its session.
    let d5 = out.message().await.unwrap().unwrap();
    assert_eq!(d5.case, proto::DecisionCase::Rejected as i32);
    assert_eq!(d5.rejected_field, "job_id");
    assert_eq!(d5.job_id, id);
    assert!(d5.reason.contains("no-such-job"), "{}", d5.reason);
    let d6 = out.message().await.unwrap().unwrap();
    assert_eq!(d6.case, proto::DecisionCase::Continue as i32);
    assert_eq!(d6.sequence, 6);
    assert!(
        out.message().await.unwrap().is_none(),
        "the stream ends with its input"
    );
    // 3 cm more droop than predicted (beyond the 2 cm tolerance, within the 6 cm halt limit):
    // corrected, with the joint angles per robot the move to the correction was checked with.
    let mut corrected = g
        .monitor(tokio_stream::iter(vec![obs(8, 1, droop + 0.03)]))
        .await
        .unwrap()
        .into_inner();
    let d8 = corrected.message().await.unwrap().unwrap();
    assert_eq!(
        d8.case,
        proto::DecisionCase::Correct as i32,
        "{}",
        d8.reason
    );
    assert_eq!(d8.corrected_poses.len(), 2);
    assert_eq!(d8.corrected_joints.len(), 2);
    for q in &d8.corrected_joints {
        assert_eq!(q.rad.len(), 6, "a UR10 has six joints");
        assert!(q.rad.iter().all(|a| a.is_finite()));
    }
    // A stream that opens on a job that does not exist ends with NOT_FOUND.
    let mut missing = g
        .monitor(tokio_stream::iter(vec![proto::Observation {
            job_id: "no-such-job".into(),
            ..obs(7, 1, droop)
        }]))
        .await
        .unwrap()
        .into_inner();
    let e = missing.message().await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    // The refusals are stored with the judged observations, as `rejected` naming the field; the
    // observation of a stream opened on a job that does not exist is not.
    let (_, hist) = get_json(&s, &format!("/v1/jobs/{id}/decisions")).await;
    let rows = hist["decisions"].as_array().unwrap();
    let kinds: Vec<(&str, i64)> = rows
        .iter()
        .map(|r| {
            (
                r["decision"].as_str().unwrap(),
                r["sequence"].as_i64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        kinds,
        vec![
            ("continue", 1),
            ("halt", 2),
            ("rejected", 3),
            ("continue", 4),
            ("rejected", 5),
            ("continue", 6),
            ("correct", 8)
        ],
        "{hist}"
    );
    let stored: Value = serde_json::from_str(rows[6]["detail"].as_str().unwrap()).unwrap();
    assert_eq!(
        stored["corrected"][1]["joints_rad"]
            .as_array()
            .map(Vec::len),
        Some(6),
        "{stored}"
    );
    let refused = &rows[2];
    assert_eq!(refused["stage"], 7);
    assert!(
        refused["reason"].as_str().unwrap().starts_with("stage"),
        "{refused}"
    );
    let detail: Value = serde_json::from_str(refused["detail"].as_str().unwrap()).unwrap();
    assert_eq!(detail["rejected_field"], "stage", "{detail}");

    // Executions: the observations naming one share a session kept in the database, which a
    // later stream (or REST call) naming it resumes. In `ply-1` stage 1 is corrected; a second
    // stream on `ply-1` judges the same reading against the corrected state's expectation,
    // while `ply-2` judges it against the plan's archive and corrects again.
    let in_execution = |seq: u64, value: f64, e: &str| proto::Observation {
        execution_id: e.into(),
        ..obs(seq, 1, value)
    };
    let droop_error = |d: &proto::Decision| {
        d.errors
            .iter()
            .find(|e| e.name == "droop")
            .cloned()
            .unwrap()
    };
    let first = |v: Vec<proto::Observation>| {
        let mut g = g.clone();
        async move {
            let mut out = g.monitor(tokio_stream::iter(v)).await.unwrap().into_inner();
            let mut got = Vec::new();
            while let Some(d) = out.message().await.unwrap() {
                got.push(d);
            }
            got
        }
    };
    let a = first(vec![in_execution(20, droop + 0.03, "ply-1")]).await;
    assert_eq!(
        a[0].case,
        proto::DecisionCase::Correct as i32,
        "{}",
        a[0].reason
    );
    assert_eq!(a[0].execution_id, "ply-1");
    let b = first(vec![
        in_execution(21, droop + 0.03, "ply-1"),
        in_execution(22, droop + 0.03, "ply-2"),
    ])
    .await;
    assert_ne!(
        b[0].case,
        proto::DecisionCase::Rejected as i32,
        "{}",
        b[0].reason
    );
    let resumed = droop_error(&b[0]).archived;
    assert!(
        (resumed - droop).abs() > 1e-6,
        "resumed against the plan's droop {droop}"
    );
    // One stream monitors one execution.
    assert_eq!(b[1].case, proto::DecisionCase::Rejected as i32);
    assert_eq!(b[1].rejected_field, "execution_id");
    let c = first(vec![in_execution(23, droop + 0.03, "ply-2")]).await;
    assert_eq!(
        c[0].case,
        proto::DecisionCase::Correct as i32,
        "{}",
        c[0].reason
    );
    assert_eq!(droop_error(&c[0]).archived, droop);
    // Over REST, naming the execution judges on its session too.
    let r = client()
        .post(s.url(&format!("/v1/jobs/{id}/observations")))
        .json(&json!({"stage": 1, "sequence": 24, "execution_id": "ply-1",
                       "measured": [{"name": "droop", "value": droop + 0.03}]}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["execution_id"], "ply-1", "{v}");
    let reference = v["errors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["name"] == "droop")
        .unwrap()["reference"]
        .as_f64()
        .unwrap();
    assert_eq!(reference, resumed);
    let (_, ex) = get_json(&s, &format!("/v1/jobs/{id}/executions")).await;
    let list = ex["executions"].as_array().unwrap();
    let summary: Vec<(&str, i64, Vec<i64>)> = list
        .iter()
        .map(|e| {
            (
                e["execution_id"].as_str().unwrap(),
                e["observations"].as_i64().unwrap(),
                e["corrected_stages"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_i64().unwrap())
                    .collect(),
            )
        })
        .collect();
    assert_eq!(
        summary,
        vec![("ply-1", 3, vec![1]), ("ply-2", 1, vec![1])],
        "{ex}"
    );
    let (code, one) = get_json(&s, &format!("/v1/jobs/{id}/executions/ply-1?state=true")).await;
    assert_eq!(code, 200);
    assert_eq!(one["state"]["stages"][0]["stage"], 1, "{one}");
    let (code, _) = get_json(&s, &format!("/v1/jobs/{id}/executions/ply-9")).await;
    assert_eq!(code, 404);
    let (_, hist) = get_json(&s, &format!("/v1/jobs/{id}/decisions?execution_id=ply-1")).await;
    let seqs: Vec<i64> = hist["decisions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["sequence"].as_i64().unwrap())
        .collect();
    assert_eq!(seqs, vec![20, 21, 22, 24], "{hist}");
    // Two streams open on one execution take turns on its stored session: a stream whose
    // session was opened before another stream corrected stage 1 judges its next observation
    // on the corrected state, not on the plan it had taken up (which would correct again).
    let (feed, rx) = tokio::sync::mpsc::channel(4);
    let mut early = g
        .clone()
        .monitor(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    feed.send(in_execution(30, droop, "ply-3")).await.unwrap();
    let opened = early.message().await.unwrap().unwrap();
    assert_ne!(
        opened.case,
        proto::DecisionCase::Rejected as i32,
        "{}",
        opened.reason
    );
    let other = first(vec![in_execution(31, droop + 0.03, "ply-3")]).await;
    assert_eq!(
        other[0].case,
        proto::DecisionCase::Correct as i32,
        "{}",
        other[0].reason
    );
    feed.send(in_execution(32, droop + 0.03, "ply-3"))
        .await
        .unwrap();
    let late = early.message().await.unwrap().unwrap();
    assert_ne!(
        late.case,
        proto::DecisionCase::Rejected as i32,
        "{}",
        late.reason
    );
    let taken_up = droop_error(&late).archived;
    assert!(
        (taken_up - droop).abs() > 1e-6,
        "the early stream judged against the plan's droop {droop}: {}",
        late.reason
    );
    drop(feed);
    assert!(early.message().await.unwrap().is_none());
    let (_, three) = get_json(&s, &format!("/v1/jobs/{id}/executions/ply-3")).await;
    assert_eq!(three["observations"], 3, "{three}");
    // Concurrent REST calls on one execution are judged one after the other: each sees the
    // state the one before left, as the same calls in sequence on another execution do.
    let rest = |e: &'static str, seq: u64| {
        let url = s.url(&format!("/v1/jobs/{id}/observations"));
        async move {
            let v: Value = client()
                .post(url)
                .json(&json!({"stage": 1, "sequence": seq, "execution_id": e,
                               "measured": [{"name": "droop", "value": droop + 0.03}]}))
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            v
        }
    };
    let mut in_turn = Vec::new();
    for seq in 40..44 {
        in_turn.push(rest("ply-4", seq).await["decision"].clone());
    }
    let calls: Vec<_> = (50..54)
        .map(|seq| tokio::spawn(rest("ply-5", seq)))
        .collect();
    let mut at_once = Vec::new();
    for c in calls {
        at_once.push(c.await.unwrap());
    }
    let (_, hist5) = get_json(&s, &format!("/v1/jobs/{id}/decisions?execution_id=ply-5")).await;
    let order: Vec<Value> = hist5["decisions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["decision"].clone())
        .collect();
    assert_eq!(
        order, in_turn,
        "concurrent calls each judged on the plan's state"
    );
    assert_eq!(
        in_turn.iter().filter(|d| *d == "correct").count(),
        1,
        "{in_turn:?}"
    );
    assert!(
        at_once.iter().all(|v| v["execution_id"] == "ply-5"),
        "every call answered with a decision"
    );
    // A stream opened in no execution stays in none.
    let d = first(vec![obs(26, 1, droop), in_execution(27, droop, "ply-1")]).await;
    assert_eq!(d[1].case, proto::DecisionCase::Rejected as i32);
    assert_eq!(d[1].rejected_field, "execution_id");
    assert!(d[1].reason.contains("no execution"), "{}", d[1].reason);
    // An execution id that is too long ends the stream it would open.
    let mut long = g
        .monitor(tokio_stream::iter(vec![in_execution(
            25,
            droop,
            &"x".repeat(201),
        )]))
        .await
        .unwrap()
        .into_inner();
    let e = long.message().await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("execution_id"), "{}", e.message());
}

#[tokio::test(flavor = "multi_thread")]
async fn health_reflection_openapi_and_metrics() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;

    let s = Server::start(1, &[]);
    let channel = tonic::transport::Channel::from_shared(s.grpc.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut h = HealthClient::new(channel.clone());
    for service in ["", "layup.v1.Planner"] {
        let r = h
            .check(HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.status, ServingStatus::Serving as i32, "{service}");
    }
    let mut refl = ServerReflectionClient::new(channel);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut resp = refl
        .server_reflection_info(tokio_stream::iter(vec![req]))
        .await
        .unwrap()
        .into_inner();
    let m = resp.message().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(l)) = m.message_response else {
        panic!("unexpected reflection answer {m:?}");
    };
    let names: Vec<String> = l.service.into_iter().map(|s| s.name).collect();
    assert!(names.contains(&"layup.v1.Planner".to_string()), "{names:?}");
    assert!(
        names.contains(&"grpc.health.v1.Health".to_string()),
        "{names:?}"
    );

    let (code, doc) = get_json(&s, "/openapi.json").await;
    assert_eq!(code, 200);
    for p in [
        "/v1/jobs",
        "/v1/jobs/{id}",
        "/v1/jobs/{id}/plan",
        "/v1/batches",
        "/v1/molds",
        "/v1/jobs/{id}/executions",
        "/v1/jobs/{id}/executions/{execution_id}",
    ] {
        assert!(doc["paths"][p].is_object(), "{p} missing");
    }
    for p in [
        "/v1/jobs/{id}",
        "/v1/jobs/{id}/executions/{execution_id}",
        "/v1/molds/{id}",
    ] {
        assert!(doc["paths"][p]["delete"].is_object(), "DELETE {p} missing");
    }
    assert_eq!(
        doc["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]["application/json"]["schema"]["$ref"],
        "#/components/schemas/Job"
    );
    assert!(doc["components"]["schemas"]["Job"]["properties"]["ply"].is_object());
    // A request line over the HTTP layer's limit answers 414 on any path, documented as such.
    // (Over 64 KiB: HTTP clients refuse to build such a request, so it goes raw.)
    {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let addr = s.http.trim_start_matches("http://").to_string();
        let mut tcp = tokio::net::TcpStream::connect(&addr).await.unwrap();
        let line = format!(
            "GET /v1/jobs/{} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n",
            "x".repeat(70_000)
        );
        tcp.write_all(line.as_bytes()).await.unwrap();
        let mut answer = Vec::new();
        let _ = tcp.read_to_end(&mut answer).await;
        let head = String::from_utf8_lossy(&answer[..answer.len().min(40)]).to_string();
        assert!(head.starts_with("HTTP/1.1 414"), "{head}");
    }
    for (path, ops) in doc["paths"].as_object().unwrap() {
        for (method, op) in ops.as_object().unwrap() {
            assert!(op["responses"]["414"].is_object(), "{method} {path}");
        }
    }
    // Without tokens the server takes every request unauthenticated: the contract asks for no
    // token (a client generated from it sends none, a checker expects none).
    assert!(!doc["paths"].to_string().contains("security"), "{doc}");
    assert!(doc["components"]["securitySchemes"].is_null());
    // This server has no mold directory: a JOB's mold is an uploaded id or inline, and the
    // contract offers only those (it refuses `mold.file`, see above); the base64 clouds are
    // declared as such.
    let forms = doc["components"]["schemas"]["Job"]["properties"]["mold"]["oneOf"]
        .as_array()
        .unwrap();
    let required: Vec<&Value> = forms.iter().map(|f| &f["required"]).collect();
    assert_eq!(
        required,
        [&json!(["id"]), &json!(["vertices", "triangles"])],
        "{forms:?}"
    );
    assert_eq!(
        doc["components"]["schemas"]["CloudBody"]["properties"]["xyz_f32_base64"]["format"],
        "byte"
    );
    // The bounds the server enforces are in the contract (a schema-driven fuzzer's valid
    // requests are then accepted).
    let params = |path: &str, method: &str| -> Vec<serde_json::Value> {
        doc["paths"][path][method]["parameters"]
            .as_array()
            .unwrap()
            .clone()
    };
    let param = |path: &str, method: &str, name: &str| -> serde_json::Value {
        params(path, method)
            .into_iter()
            .find(|p| p["name"] == name)
            .unwrap_or_else(|| panic!("{method} {path} has no {name}"))["schema"]
            .clone()
    };
    let priority = param("/v1/jobs", "post", "priority");
    assert_eq!(
        (priority["minimum"].as_i64(), priority["maximum"].as_i64()),
        (Some(-1000), Some(1000))
    );
    let limit = param("/v1/jobs", "get", "limit");
    assert_eq!(
        (limit["minimum"].as_i64(), limit["maximum"].as_i64()),
        (Some(1), Some(500))
    );
    assert_eq!(
        param("/v1/molds", "post", "format")["pattern"],
        "^(stl|obj|ply)$"
    );
    assert_eq!(
        param("/v1/jobs", "post", "Idempotency-Key")["maxLength"],
        200
    );
    let batch = &doc["components"]["schemas"]["BatchRequest"]["properties"];
    assert_eq!(batch["jobs"]["minItems"], 1);
    assert_eq!(batch["jobs"]["items"]["$ref"], "#/components/schemas/Job");
    let wrench = &doc["components"]["schemas"]["WrenchBody"]["properties"]["force_n"];
    assert_eq!(
        (wrench["minItems"].as_i64(), wrench["maxItems"].as_i64()),
        (Some(3), Some(3))
    );
    let r = client().get(s.url("/docs/")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let (code, _) = get_json(&s, "/readyz").await;
    assert_eq!(code, 200);
    let (_, _) = submit(&s, &table_job(), None).await;
    let m = client()
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(m.contains("layup_queue_depth"), "{m}");
    assert!(m.contains("layup_jobs{status=\"queued\"}"), "{m}");
    assert!(m.contains("layup_jobs_submitted_total 1"), "{m}");

    // The documented request examples are accepted as they stand: a job, a batch of it, and
    // an observation of the job's stage 1.
    let example = |path: &str| {
        doc["paths"][path]["post"]["requestBody"]["content"]["application/json"]["example"].clone()
    };
    let (code, job) = submit(&s, &example("/v1/jobs"), None).await;
    assert_eq!(code, 202, "the job example: {job}");
    let r = client()
        .post(s.url("/v1/batches"))
        .json(&example("/v1/batches"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202, "the batch example");
    let id = job["id"].as_str().unwrap();
    wait_job(&s, id, Duration::from_secs(300), status_is("succeeded")).await;
    let r = client()
        .post(s.url(&format!("/v1/jobs/{id}/observations")))
        .json(&example("/v1/jobs/{id}/observations"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200, "the observation example");
    // Its decision's links lead to the execution it was judged in (the job's id from the
    // request's path, the execution's from the decision).
    let decision: Value = r.json().await.unwrap();
    let link = &doc["paths"]["/v1/jobs/{id}/observations"]["post"]["responses"]["200"]["links"]["get_execution"]
        ["parameters"];
    assert_eq!(link["id"], "$request.path.id");
    let pointer = link["execution_id"]
        .as_str()
        .unwrap()
        .strip_prefix("$response.body#")
        .unwrap();
    let execution = decision.pointer(pointer).and_then(Value::as_str).unwrap();
    let (code, v) = get_json(&s, &format!("/v1/jobs/{id}/executions/{execution}")).await;
    assert_eq!(code, 200, "{v}");
    // The mold upload's example (a body and its `format`) is accepted as it stands.
    let upload = &doc["paths"]["/v1/molds"]["post"];
    let stl = upload["requestBody"]["content"]["application/octet-stream"]["example"]
        .as_str()
        .unwrap();
    let format = upload["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "format")
        .and_then(|p| p["example"].as_str())
        .unwrap();
    let r = client()
        .post(s.url(&format!("/v1/molds?format={format}")))
        .header("content-type", "application/octet-stream")
        .body(stl.to_string())
        .send()
        .await
        .unwrap();
    let code = r.status().as_u16();
    let mold: Value = r.json().await.unwrap();
    assert_eq!(code, 201, "the mold example: {mold}");
    assert_eq!(mold["triangles"], 2, "{mold}");
}

/// Planning runs on threads at `planner_nice`; the monitor's own pool keeps normal priority.
#[cfg(target_os = "linux")]
#[tokio::test(flavor = "multi_thread")]
async fn planner_threads_run_at_the_configured_niceness() {
    let s = Server::start(1, &[("LAYUP_PLANNER_NICE", "7")]);
    let (_, j) = submit(&s, &table_job(), None).await;
    let id = j["id"].as_str().unwrap().to_string();
    wait_job(&s, &id, Duration::from_secs(120), status_is("succeeded")).await;
    let mut nice = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{}/task", s.pid())).unwrap() {
        let t = t.unwrap().path();
        let comm = std::fs::read_to_string(t.join("comm")).unwrap_or_default();
        if !comm.starts_with("layup-plan-") {
            continue;
        }
        let stat = std::fs::read_to_string(t.join("stat")).unwrap();
        // Fields after the parenthesised name start at field 3 (state); nice is field 19.
        let rest = &stat[stat.rfind(')').unwrap() + 1..];
        let v: i64 = rest.split_whitespace().nth(16).unwrap().parse().unwrap();
        nice.push(v);
    }
    assert!(!nice.is_empty(), "no planner threads found");
    assert!(nice.iter().all(|&n| n == 7), "{nice:?}");
}

/// A job whose time budget runs out before any plan is known fails with `time_limit` and the
/// report of what the search found (every stage is infeasible here, so the complete search would
/// end `no_feasible_plan` only after solving every state); gRPC shows the same kind. The
/// server's `max_planning_s` caps a job's own longer budget.
#[tokio::test(flavor = "multi_thread")]
async fn a_job_out_of_planning_time_fails_with_time_limit_and_its_report() {
    let s = Server::start(1, &[("LAYUP_MAX_PLANNING_S", "1")]);
    let mut job = slow_job("budgeted");
    job["limits"] = json!({"max_draping_distance_m": 0.0001});
    job["search"]["time_limit"] = json!(1000.0);
    let (code, body) = submit(&s, &job, None).await;
    assert_eq!(code, 202, "{body}");
    let id = body["id"].as_str().unwrap().to_string();
    let v = wait_job(&s, &id, LONG, status_is("failed")).await;
    assert_eq!(v["error"]["kind"], "time_limit", "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("time limit of 1 s"),
        "{v}"
    );
    let report = &v["error"]["detail"]["no_plan"];
    assert_eq!(report["time_limit_s"], 1.0, "{v}");
    assert!(!report["blocking"].as_array().unwrap().is_empty(), "{v}");
    assert!(f(&report["planning_seconds"]) >= 1.0, "{v}");
    let mut c = s.grpc_client().await;
    let g = c
        .get_job(proto::GetJobRequest { job_id: id.clone() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(g.error_kind, "time_limit");
}

/// The web page: `/` leads to `/ui`, a self-contained HTML page (no external script) that reads
/// the API the browser can reach — readiness, the metrics' queue depth and jobs by status, the
/// jobs, a job's plan with its stages' sheets and constraints, or the no-plan account — and
/// whose script parses (checked with node where node is installed).
#[tokio::test(flavor = "multi_thread")]
async fn the_web_page_reads_the_api() {
    let s = Server::start(1, &[]);
    let c = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap();
    let r = c.get(s.url("/")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 303);
    assert_eq!(r.headers()["location"], "/ui");
    let r = c.get(s.url("/ui")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    let page = r.text().await.unwrap();
    for used in [
        "/readyz",
        "/metrics",
        "layup_queue_depth",
        "layup_jobs",
        "/v1/jobs?",
        "/plan",
        "sheet.obj",
        "mold.obj",
        "no_plan",
        "blocking",
        "retreat",
    ] {
        assert!(page.contains(used), "the page does not read {used}");
    }
    assert!(
        !page.contains("<script src"),
        "the page loads an external script"
    );
    // What it reads is there: the metrics lines it parses.
    let metrics = client()
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(metrics.lines().any(|l| l.starts_with("layup_queue_depth ")));
    assert!(
        metrics
            .lines()
            .any(|l| l.starts_with("layup_workers_busy "))
    );
    assert!(
        metrics
            .lines()
            .any(|l| l.starts_with("layup_jobs{status=\"queued\"} "))
    );
    if std::process::Command::new("node")
        .arg("--version")
        .output()
        .is_ok()
    {
        let (a, b) = (
            page.find("<script>").unwrap() + 8,
            page.find("</script>").unwrap(),
        );
        let dir = tempfile::tempdir().unwrap();
        let js = dir.path().join("ui.js");
        std::fs::write(&js, &page[a..b]).unwrap();
        let out = std::process::Command::new("node")
            .arg("--check")
            .arg(&js)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // The page's script run against this server for a job (tests/js/ui_harness.js stands
        // in for the DOM and the canvas): what it drew, in pixels and TCP marks.
        // With `then`, `ids[0]` is clicked, then `ids[1]` while the first one's answers are
        // still on their way (the harness holds them back).
        let page_of = |ids: &[&str]| {
            let out = std::process::Command::new("node")
                .arg(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/tests/js/ui_harness.js"
                ))
                .arg(&js)
                .arg(s.url(""))
                .args(ids)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            serde_json::from_slice::<Value>(&out.stdout).unwrap()
        };
        let page_for = |id: &str| page_of(&[id]);
        let px = |drawn: &Value, k: &str| drawn[k].as_u64().unwrap();
        // A planned job: the stage's sheet and, around it, the job's mold — the table is larger
        // than the sheet, so both show — and the mold goes when its box is unticked.
        let (code, job) = submit(&s, &table_job(), None).await;
        assert_eq!(code, 202, "{job}");
        let id = job["id"].as_str().unwrap();
        wait_job(&s, id, LONG, status_is("succeeded")).await;
        let drawn = page_for(id);
        assert!(px(&drawn, "sheet_px") > 20_000, "{drawn}");
        assert!(px(&drawn, "mold_px") > 5_000, "{drawn}");
        assert_eq!(px(&drawn, "marks"), 2, "the two grippers' TCPs: {drawn}");
        assert_eq!(px(&drawn, "mold_px_hidden"), 0, "{drawn}");
        assert!(
            drawn["detail"].as_str().unwrap().contains("mold.obj"),
            "{drawn}"
        );
        // A job without a plan (no droop is small enough): its account, and the mold drawn
        // with the TCPs of the blocking stage's closest-to-feasible state.
        let mut tight = table_job();
        tight["limits"]["max_droop_m"] = json!(1e-6);
        let (code, job) = submit(&s, &tight, None).await;
        assert_eq!(code, 202, "{job}");
        let failed = job["id"].as_str().unwrap();
        wait_job(&s, failed, LONG, status_is("failed")).await;
        let drawn = page_for(failed);
        assert_eq!(px(&drawn, "sheet_px"), 0, "{drawn}");
        assert!(px(&drawn, "mold_px") > 50_000, "{drawn}");
        assert_eq!(px(&drawn, "marks"), 2, "{drawn}");
        let detail = drawn["detail"].as_str().unwrap();
        assert!(
            detail.contains("Closest state of stage 0") && detail.contains("droop"),
            "{drawn}"
        );
        // Clicked one after the other, the planned job answering late: the page shows the job
        // clicked last, not the one whose answers came last.
        let drawn = page_of(&[id, failed]);
        assert_eq!(px(&drawn, "sheet_px"), 0, "{drawn}");
        assert!(px(&drawn, "mold_px") > 50_000, "{drawn}");
        let detail = drawn["detail"].as_str().unwrap();
        assert!(
            detail.contains("Closest state of stage 0") && !detail.contains("mold.obj"),
            "{drawn}"
        );
    }
}
