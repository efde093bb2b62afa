//! `layup plan` and `layup export` black-box on the small table job.

use std::process::Command;

fn layup() -> Command {
    Command::new(env!("CARGO_BIN_EXE_layup"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("layup-{}-{name}", std::process::id()))
}

/// `examples/table_job.json` as JSON, to edit.
fn table_job() -> serde_json::Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/table_job.json"
    ))
    .unwrap();
    serde_json::from_str(&text).unwrap()
}

/// `layup plan -q` on `job` written to `path` (the plan or no-plan report on stdout).
fn plan_quietly(job: &serde_json::Value, path: &std::path::Path) -> std::process::Output {
    std::fs::write(path, job.to_string()).unwrap();
    layup()
        .args(["plan", path.to_str().unwrap(), "-q"])
        .output()
        .unwrap()
}

#[test]
fn plan_then_export_a_stage() {
    let job = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/table_job.json");
    let out = tmp("plan.json");
    let r = layup()
        .args(["plan", job, "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // Not a terminal: plain progress lines and a summary on stderr.
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("solved") && err.contains("plan: 3 stages"),
        "{err}"
    );
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let stages = plan["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 3);
    let n = plan["mesh"]["rest"].as_array().unwrap().len();
    for s in stages {
        assert_eq!(s["grasps"].as_array().unwrap().len(), 2);
        assert_eq!(s["constraints"].as_object().unwrap().len(), 8);
        for (_, c) in s["constraints"].as_object().unwrap() {
            assert_eq!(c["satisfied"], true);
        }
        assert_eq!(s["vertices"].as_array().unwrap().len(), n);
        assert_eq!(s["grasps"][0]["joints"].as_array().unwrap().len(), 6);
    }
    let total: f64 = stages
        .iter()
        .map(|s| s["transition_time_s"].as_f64().unwrap())
        .sum();
    assert!((total - plan["total_time_s"].as_f64().unwrap()).abs() < 1e-9);

    let obj = tmp("stage1.obj");
    let r = layup()
        .args([
            "export",
            out.to_str().unwrap(),
            "--stage",
            "1",
            "--obj",
            obj.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let text = std::fs::read_to_string(&obj).unwrap();
    assert_eq!(text.lines().filter(|l| l.starts_with("v ")).count(), n);
    assert_eq!(
        text.lines().filter(|l| l.starts_with("f ")).count(),
        plan["mesh"]["triangles"].as_array().unwrap().len()
    );

    let r = layup()
        .args([
            "export",
            out.to_str().unwrap(),
            "--stage",
            "7",
            "--obj",
            obj.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--stage"));
    std::fs::remove_file(&out).ok();
    std::fs::remove_file(&obj).ok();
}

/// The table job planned with the HHJ bending energy (`search.bending`): a feasible plan, every
/// archived stage meeting every constraint.
#[test]
fn a_job_plans_with_the_hhj_bending_energy() {
    let mut job = table_job();
    job["search"]["bending"] = serde_json::json!("hhj");
    let path = tmp("hhj_job.json");
    let r = plan_quietly(&job, &path);
    std::fs::remove_file(&path).ok();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let plan: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let stages = plan["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 3);
    for s in stages {
        for (name, c) in s["constraints"].as_object().unwrap() {
            assert_eq!(c["satisfied"], true, "{name}");
        }
    }
}

#[test]
fn an_infeasible_job_exits_1_with_the_account() {
    let mut job = table_job();
    job["limits"] = serde_json::json!({"min_manipulability": 5.0});
    let path = tmp("infeasible.json");
    let r = plan_quietly(&job, &path);
    assert_eq!(r.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["feasible"], false);
    let b = &v["no_plan"]["blocking"];
    assert_eq!(b.as_array().unwrap().len(), 3);
    assert!(b[0]["rejected_by"]["manipulability"].as_u64().unwrap() > 0);
    assert!(String::from_utf8_lossy(&r.stderr).contains("no feasible plan"));
    // Bad search settings are bad input, named by their field.
    job["limits"] = serde_json::json!({});
    for (search, field) in [
        (serde_json::json!({"fraction": 2.0}), "search.fraction"),
        (
            serde_json::json!({"chord_ratio": 1.2}),
            "search.chord_ratio",
        ),
        (
            serde_json::json!({"chord_ratios": [0.99, 0.3]}),
            "search.chord_ratios",
        ),
        (
            serde_json::json!({"chord_ratios": []}),
            "search.chord_ratios",
        ),
        (
            serde_json::json!({"chord_ratio": 0.99, "chord_ratios": [0.98]}),
            "search.chord_ratio",
        ),
        (serde_json::json!({"time_limit": 0.5}), "search.time_limit"),
    ] {
        job["search"] = search;
        let r = plan_quietly(&job, &path);
        assert_eq!(r.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&r.stderr).contains(field));
    }
    std::fs::remove_file(&path).ok();
}

#[test]
fn the_mold_triangle_limit_is_a_setting() {
    let job = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/parts/part_b.json");
    let r = layup()
        .args(["validate", job])
        .env("LAYUP_MAX_MOLD_TRIANGLES", "1000")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("mold.file") && err.contains("limit of 1000"),
        "{err}"
    );
    let r = layup()
        .args(["validate", job])
        .env("LAYUP_MAX_MOLD_TRIANGLES", "many")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
}

/// `--time-limit`: checked like the job field; part C cannot be planned in one second (its
/// first states take longer), so the run exits 1 with the time-limit account.
#[test]
fn a_plan_out_of_time_exits_1_with_what_it_found() {
    let job = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/parts/part_c.json");
    let r = layup()
        .args(["plan", job, "-q", "--time-limit", "0"])
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--time-limit"));
    let t0 = std::time::Instant::now();
    let r = layup()
        .args(["plan", job, "-q", "--time-limit", "1"])
        .output()
        .unwrap();
    assert_eq!(
        r.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(t0.elapsed().as_secs_f64() < 60.0);
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["feasible"], false);
    assert_eq!(v["kind"], "time_limit");
    assert_eq!(v["no_plan"]["time_limit_s"], 1.0);
    assert!(!v["no_plan"]["blocking"].as_array().unwrap().is_empty());
    assert!(String::from_utf8_lossy(&r.stderr).contains("time limit of 1 s"));
}
