//! Offline monitoring over REST, black-box: a recorded observation (JSON with a base64 cloud and
//! gripper forces, or a PLY file) that matches the plan's prediction continues; bad observations
//! are refused naming the field; decisions are stored with the job.

mod support;

use std::time::Duration;

use base64::Engine;
use serde_json::{Value, json};
use support::*;

/// Points on the predicted sheet: vertices, edge midpoints and centroids of every triangle.
fn sheet_points(stage: &Value, mesh: &Value) -> Vec<[f32; 3]> {
    let v: Vec<[f64; 3]> = stage["vertices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let a = p.as_array().unwrap();
            [
                a[0].as_f64().unwrap(),
                a[1].as_f64().unwrap(),
                a[2].as_f64().unwrap(),
            ]
        })
        .collect();
    let mut out: Vec<[f32; 3]> = v.iter().map(|p| p.map(|x| x as f32)).collect();
    for t in mesh["triangles"].as_array().unwrap() {
        let t: Vec<usize> = t
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i.as_u64().unwrap() as usize)
            .collect();
        let (a, b, c) = (v[t[0]], v[t[1]], v[t[2]]);
        for w in [
            [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
            [0.5, 0.5, 0.0],
            [0.0, 0.5, 0.5],
            [0.5, 0.0, 0.5],
        ] {
            out.push([0, 1, 2].map(|k| (w[0] * a[k] + w[1] * b[k] + w[2] * c[k]) as f32));
        }
    }
    out
}

async fn post(s: &Server, path: &str, body: Value) -> (u16, Value) {
    let r = client().post(s.url(path)).json(&body).send().await.unwrap();
    let code = r.status().as_u16();
    (code, r.json().await.unwrap())
}

#[tokio::test(flavor = "multi_thread")]
async fn recorded_observations_are_judged_and_stored() {
    let s = Server::start(1, &[]);
    let (_, j) = submit(&s, &table_job(), None).await;
    let id = j["id"].as_str().unwrap().to_string();
    wait_job(&s, &id, Duration::from_secs(120), status_is("succeeded")).await;
    let (_, st) = get_json(&s, &format!("/v1/jobs/{id}/stages/1")).await;
    let pts = sheet_points(&st["stage"], &st["mesh"]);
    let bytes: Vec<u8> = pts
        .iter()
        .flat_map(|p| p.iter().flat_map(|c| c.to_le_bytes()))
        .collect();
    let b64 = base64::engine::general_purpose::STANDARD.encode(&bytes);
    let wrenches: Vec<Value> = st["stage"]["grasps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| json!({"robot": g["robot"], "force_n": g["reaction_force_n"]}))
        .collect();

    // What the plan predicted, seen exactly: continue.
    let (code, d) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "sequence": 5, "clouds": [{"sensor_id": "rec", "xyz_f32_base64": b64}],
               "wrenches": wrenches}),
    )
    .await;
    assert_eq!(code, 200, "{d}");
    assert_eq!(d["decision"], "continue", "{d}");
    assert_eq!(d["sequence"], 5);
    // Integers written as floats (JSON Schema counts 1.0 as an integer): the same decision.
    let float_wrenches: Vec<Value> = wrenches
        .iter()
        .map(|w| json!({"robot": w["robot"].as_f64().unwrap(), "force_n": w["force_n"]}))
        .collect();
    let (code, d2) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1.0, "sequence": 6.0, "clouds": [{"sensor_id": "rec", "xyz_f32_base64": b64}],
               "wrenches": float_wrenches}),
    )
    .await;
    assert_eq!(code, 200, "{d2}");
    assert_eq!(
        (&d2["decision"], &d2["sequence"]),
        (&d["decision"], &json!(6))
    );
    assert_eq!(d2["errors"], d["errors"]);
    // Vertices within the mold band (1 cm) are invisible to the pipeline; the rest is seen.
    assert!(d["cloud"]["coverage"].as_f64().unwrap() > 0.5, "{d}");
    // The observed shape reproduces every measured constraint of the prediction.
    for e in d["errors"].as_array().unwrap() {
        if !e["name"].as_str().unwrap().starts_with("force") {
            assert!(e["error"].as_f64().unwrap().abs() < 1e-3, "{e}");
        }
    }
    assert!(
        d["cloud"]["deviation_p95_m"].as_f64().unwrap() < 1e-3,
        "{d}"
    );
    let material = d["errors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["name"] == "material_error")
        .expect("forces give a material estimate");
    assert!(
        material["error"].as_f64().unwrap().abs() < 1e-3,
        "{material}"
    );

    // The same cloud as a PLY file.
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        pts.len()
    );
    for p in &pts {
        ply.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    let r = client()
        .post(s.url(&format!("/v1/jobs/{id}/stages/1/cloud?format=ply")))
        .body(ply)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let d: Value = r.json().await.unwrap();
    assert_eq!(d["decision"], "continue", "{d}");

    // The sheet seen 12 cm off its prediction: halt (deviation beyond its limit).
    let far: Vec<u8> = pts
        .iter()
        .flat_map(|p| [p[0], p[1], p[2] + 0.12])
        .flat_map(|c| c.to_le_bytes())
        .collect();
    let (code, d) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "clouds": [{"xyz_f32_base64":
            base64::engine::general_purpose::STANDARD.encode(&far)}]}),
    )
    .await;
    assert_eq!(code, 200, "{d}");
    assert_eq!(d["decision"], "halt", "{d}");

    // Bad observations name the field.
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "clouds": [{"xyz_f32_base64":
            base64::engine::general_purpose::STANDARD.encode([0u8; 13])}]}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("clouds[0].xyz_f32_base64")),
        "{e}"
    );
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "clouds": [{"xyz_f32_base64": "***"}]}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("clouds[0].xyz_f32_base64")),
        "{e}"
    );
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 9, "measured": [{"name": "droop", "value": 0.1}]}),
    )
    .await;
    assert_eq!((code, e["field"].as_str()), (422, Some("stage")), "{e}");
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 0, "measured": [{"name": "sag", "value": 0.1}]}),
    )
    .await;
    assert_eq!((code, e["field"].as_str()), (422, Some("measured")), "{e}");
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": "one"}),
    )
    .await;
    assert_eq!((code, e["field"].as_str()), (422, Some("stage")), "{e}");
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1.5, "measured": [{"name": "droop", "value": 0.1}]}),
    )
    .await;
    assert_eq!((code, e["field"].as_str()), (422, Some("stage")), "{e}");
    // A sequence is stored as a signed 64-bit integer: 2^63 - 1 is echoed (a droop 2.5 cm over
    // the plan's, so corrected), 2^63 refused.
    let (code, d) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "sequence": i64::MAX, "measured": [{"name": "droop", "value": 0.1}]}),
    )
    .await;
    assert_eq!((code, d["sequence"].as_i64()), (200, Some(i64::MAX)), "{d}");
    assert_eq!(d["decision"], "correct", "{d}");
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "sequence": 1u64 << 63, "measured": [{"name": "droop", "value": 0.1}]}),
    )
    .await;
    assert_eq!((code, e["field"].as_str()), (422, Some("sequence")), "{e}");
    // Joint angles for one robot of two, or too few for a UR10.
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "measured": [{"name": "droop", "value": 0.1}],
               "joint_angles": [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("joint_angles")),
        "{e}"
    );
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "measured": [{"name": "droop", "value": 0.1}],
               "joint_angles": [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0]]}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("joint_angles[1]")),
        "{e}"
    );
    // A force no gripper can feel (a sensor fault, or kN read as N) and two readings for one
    // robot are refused, not judged.
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "wrenches": [{"robot": 0, "force_n": [0.0, 0.0, 1e300]}]}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("wrenches[0].force_n")),
        "{e}"
    );
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "wrenches": [wrenches[0].clone(), {"robot": 1, "force_n": [0.0, 2e5, 0.0]}]}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("wrenches[1].force_n")),
        "{e}"
    );
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "wrenches": [wrenches[0].clone(), wrenches[0].clone()]}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("wrenches[1].robot")),
        "{e}"
    );
    // A commanded pose no cell has (a unit error, or garbage) is refused naming the field as
    // the body spells it; one that is a pose but 0.3 m above the stage's grasp halts, the
    // offset as the error.
    let poses: Vec<Value> = st["stage"]["grasps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| json!({"position": g["position"], "rotation": g["rotation_vector"]}))
        .collect();
    let mut far = poses.clone();
    far[0]["position"][2] = json!(1e300);
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "wrenches": wrenches, "commanded_poses": far}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("commanded_poses[0].position")),
        "{e}"
    );
    let mut spun = poses.clone();
    spun[1]["rotation"] = json!([1e300, 0.0, 0.0]);
    let (code, e) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "wrenches": wrenches, "commanded_poses": spun}),
    )
    .await;
    assert_eq!(
        (code, e["field"].as_str()),
        (422, Some("commanded_poses[1].rotation")),
        "{e}"
    );
    let mut up = poses.clone();
    up[0]["position"][2] = json!(up[0]["position"][2].as_f64().unwrap() + 0.3);
    let (code, d) = post(
        &s,
        &format!("/v1/jobs/{id}/observations"),
        json!({"stage": 1, "sequence": 7, "wrenches": wrenches, "commanded_poses": up}),
    )
    .await;
    assert_eq!((code, d["decision"].as_str()), (200, Some("halt")), "{d}");
    let e0 = &d["errors"][0];
    assert_eq!(e0["name"], "commanded_offset[0]", "{d}");
    assert!((e0["error"].as_f64().unwrap() - 0.3).abs() < 1e-9, "{d}");
    let (code, _) = post(
        &s,
        "/v1/jobs/no-such-job/observations",
        json!({"stage": 0, "measured": [{"name": "droop", "value": 0.1}]}),
    )
    .await;
    assert_eq!(code, 404);
    let r = client()
        .post(s.url(&format!("/v1/jobs/{id}/stages/1/cloud?format=pcd")))
        .body("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 3\nDATA ascii\n0 0 0\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);

    // Six decisions were made (the refusals are not decisions); all are stored with the job,
    // the largest sequence as sent.
    let (code, list) = get_json(&s, &format!("/v1/jobs/{id}/decisions")).await;
    assert_eq!(code, 200);
    let ds = list["decisions"].as_array().unwrap();
    assert_eq!(ds.len(), 6, "{list}");
    assert_eq!(
        ds.iter()
            .map(|d| d["decision"].as_str().unwrap())
            .collect::<Vec<_>>(),
        [
            "continue", "continue", "continue", "halt", "correct", "halt"
        ]
    );
    assert_eq!(ds[4]["sequence"].as_i64(), Some(i64::MAX), "{list}");
    assert!(ds.iter().all(|d| d["source"] == "rest"));
}
