//! Black-box tests of `layup simulate`: bad scenarios exit with code 2 and name the field; a good
//! one prints the SPEC §8 report.

use std::process::Command;

fn layup() -> Command {
    Command::new(env!("CARGO_BIN_EXE_layup"))
}

const GOOD: &str = r#"{"ply": {"outline": [[-0.02, 0], [0.2, 0], [0.2, 0.05], [-0.02, 0.05]], "edge_length": 0.02},
 "material": {"areal_density": 0.00127, "thickness": 3e-4,
              "membrane": {"young": 5e8, "poisson": 0.3}, "bending_rigidity": 1e-3},
 "clamps": [{"region": [[-0.03, -0.01], [0, -0.01], [0, 0.06], [-0.03, 0.06]],
             "translation": [0, 0, 1], "rotation": [0, 0, 0]}],
 "gravity": [0, 0, -9.81]}"#;

fn run(text: &str) -> (i32, String, String) {
    // One directory per call: tests run in parallel and their texts may have equal lengths.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("layup-sim-{}-{call}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("s.json");
    std::fs::write(&path, text).unwrap();
    let out = layup().arg("simulate").arg(&path).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn good_scenario_reports_spec_fields() {
    let (code, stdout, stderr) = run(GOOD);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    for key in [
        "converged",
        "iterations",
        "residual",
        "energy",
        "clamps",
        "rest",
        "vertices",
        "triangles",
        "seconds",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["converged"], true);
    let n = v["rest"].as_array().unwrap().len();
    assert_eq!(v["vertices"].as_array().unwrap().len(), n);
    // The clamp holds the whole weight: areal density × area × g.
    let weight = 0.00127 * 0.22 * 0.05 * 9.81;
    let fz = v["clamps"][0]["force"][2].as_f64().unwrap();
    assert!((fz - weight).abs() < 1e-6 * weight, "{fz} vs {weight}");
    // Clamped vertices sit at z = 1 (translation).
    for (r, x) in v["rest"]
        .as_array()
        .unwrap()
        .iter()
        .zip(v["vertices"].as_array().unwrap())
    {
        if r[0].as_f64().unwrap() <= 0.0 {
            assert!((x[2].as_f64().unwrap() - 1.0).abs() < 1e-12);
        }
    }
}

fn expect_bad(text: &str, field: &str) {
    let (code, _, stderr) = run(text);
    assert_eq!(code, 2, "stderr: {stderr}");
    assert!(stderr.contains(field), "expected '{field}' in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bad_scenarios_exit_2_naming_the_field() {
    expect_bad(
        &GOOD.replace("\"thickness\": 3e-4", "\"thickness\": -3e-4"),
        "material.thickness",
    );
    expect_bad(
        &GOOD.replace("\"bending_rigidity\": 1e-3", "\"bending_rigidity\": NaN"),
        "line",
    );
    expect_bad(&GOOD.replace("\"young\": 5e8", "\"young\": 1e999"), "young");
    expect_bad(
        &GOOD.replace(
            "[[-0.03, -0.01], [0, -0.01], [0, 0.06], [-0.03, 0.06]]",
            "[[-0.5, -0.5], [-0.4, -0.5], [-0.4, -0.4], [-0.5, -0.4]]",
        ),
        "clamps[0].region",
    );
    expect_bad(
        &GOOD.replace("[[-0.02, 0], [0.2, 0], [0.2, 0.05], [-0.02, 0.05]]", "[]"),
        "ply.outline",
    );
    expect_bad(
        &GOOD.replace(
            "[[-0.02, 0], [0.2, 0], [0.2, 0.05], [-0.02, 0.05]]",
            "[[0,0],[1,1],[1,0],[0,1]]",
        ),
        "ply.outline",
    );
    expect_bad(
        &GOOD.replace("\"edge_length\": 0.02", "\"edge_length\": 0"),
        "ply.edge_length",
    );
    expect_bad(
        &GOOD.replace("\"poisson\": 0.3", "\"poisson\": \"x\""),
        "material.membrane",
    );
    expect_bad(
        &GOOD.replace(
            "\"gravity\": [0, 0, -9.81]}",
            "\"gravity\": [0, 0, -9.81], \"solver\": {\"bending\": \"plate\"}}",
        ),
        "solver.bending",
    );
    expect_bad("{", "(document)");
    // A clamp moved beyond any cell (a unit error): refused, not solved.
    let far = GOOD.replace(
        "\"translation\": [0, 0, 1]",
        "\"translation\": [0, 0, 1e300]",
    );
    assert_ne!(far, GOOD);
    expect_bad(&far, "clamps[0].translation[2]");
    // Material values no sheet has (a unit error): refused naming the field, not solved into
    // "did not converge" (an areal density of 1e300 kg/m² diverged at once before).
    for (from, to, field) in [
        (
            "\"areal_density\": 0.00127",
            "\"areal_density\": 1e300",
            "material.areal_density",
        ),
        (
            "\"thickness\": 3e-4",
            "\"thickness\": 0.3e-300",
            "material.thickness",
        ),
        (
            "\"thickness\": 3e-4",
            "\"thickness\": 3",
            "material.thickness",
        ),
        (
            "\"young\": 5e8",
            "\"young\": 5e20",
            "material.membrane.young",
        ),
        (
            "\"bending_rigidity\": 1e-3",
            "\"bending_rigidity\": 1e9",
            "material.bending_rigidity",
        ),
    ] {
        let bad = GOOD.replace(from, to);
        assert_ne!(bad, GOOD);
        expect_bad(&bad, field);
    }
    let unclamped = GOOD.replace(
        r#"[{"region": [[-0.03, -0.01], [0, -0.01], [0, 0.06], [-0.03, 0.06]],
             "translation": [0, 0, 1], "rotation": [0, 0, 0]}]"#,
        "[]",
    );
    assert_ne!(unclamped, GOOD);
    expect_bad(&unclamped, "clamps");
}

/// The HHJ element is the default bending energy; `solver.bending = "edge"` selects the edge
/// energy. The report says which ran; either clamp holds the same weight.
#[test]
fn the_bending_energy_is_selected_by_the_scenario() {
    let with = |name: &str| {
        GOOD.replace(
            "\"gravity\": [0, 0, -9.81]}",
            &format!("\"gravity\": [0, 0, -9.81], \"solver\": {{\"bending\": \"{name}\"}}}}"),
        )
    };
    let (edge, hhj) = (with("edge"), with("hhj"));
    assert_ne!(edge, GOOD);
    for (text, name) in [
        (GOOD, "hhj"),
        (hhj.as_str(), "hhj"),
        (edge.as_str(), "edge"),
    ] {
        let (code, stdout, stderr) = run(text);
        assert_eq!(code, 0, "{stderr}");
        let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        assert_eq!(v["bending_model"], name);
        assert_eq!(v["converged"], true);
        let weight = 0.00127 * 0.22 * 0.05 * 9.81;
        let fz = v["clamps"][0]["force"][2].as_f64().unwrap();
        assert!(
            (fz - weight).abs() < 1e-6 * weight,
            "{name}: {fz} vs {weight}"
        );
    }
}

/// A Peirce cantilever of other dimensions than the theory tests' (0.354 m × 0.054 m overhang,
/// B = 5.4e-2 N·m, λ = 8, l/h = 30): the clamp band's crossings of the strip's long edges once
/// left the top edge one element long (73 vertices instead of ~250) and the chord read 30.9°.
/// Exact elastica: 41.49°.
#[test]
fn a_peirce_cantilever_of_other_dimensions_reads_the_elastica_angle() {
    let (l, w, c) = (0.35385862525565803_f64, 0.054172951240884754_f64, 0.03);
    let b = 0.05377187455807102_f64;
    let rho = 8.0 * b / (9.81 * l.powi(3));
    let text = format!(
        r#"{{"ply": {{"outline": [[{x0}, 0], [{l}, 0], [{l}, {w}], [{x0}, {w}]], "edge_length": {h}}},
 "material": {{"areal_density": {rho}, "thickness": 3e-4,
              "membrane": {{"young": 5e8, "poisson": 0.3}}, "bending_rigidity": {b}}},
 "clamps": [{{"region": [[-0.04, -0.01], [0, -0.01], [0, {wc}], [-0.04, {wc}]],
             "translation": [0, 0, 0], "rotation": [0, 0, 0]}}],
 "gravity": [0, 0, -9.81]}}"#,
        x0 = -c,
        h = l / 30.0,
        wc = w + 0.01
    );
    let (code, stdout, stderr) = run(&text);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["converged"], true);
    let rest = v["rest"].as_array().unwrap();
    let x = v["vertices"].as_array().unwrap();
    assert!(rest.len() > 200, "{} vertices", rest.len());
    let tip: Vec<usize> = (0..rest.len())
        .filter(|&i| (rest[i][0].as_f64().unwrap() - l).abs() < 1e-9)
        .collect();
    let mean =
        |k: usize| tip.iter().map(|&i| x[i][k].as_f64().unwrap()).sum::<f64>() / tip.len() as f64;
    let angle = (-mean(2)).atan2(mean(0)).to_degrees();
    assert!((angle - 41.49).abs() < 0.5, "chord angle {angle}°");
}

/// A 1 m × 1 m sheet hanging from a 2 cm × 2 cm clamp at one corner swings far from its flat
/// start (426 Newton iterations at 0.05 m edges): `simulate`'s default budget settles it (400
/// did not), and the clamp carries the sheet's weight, 0.3 kg/m² · 1 m² · 9.81 m/s².
#[test]
fn a_sheet_hung_by_one_corner_settles_within_the_default_budget() {
    let text = r#"{"ply": {"outline": [[0, 0], [1, 0], [1, 1], [0, 1]], "edge_length": 0.05},
 "material": {"areal_density": 0.3, "thickness": 3e-4,
              "membrane": {"young": 5e8, "poisson": 0.3}, "bending_rigidity": 1e-3},
 "clamps": [{"region": [[-0.01, -0.01], [0.02, -0.01], [0.02, 0.02], [-0.01, 0.02]],
             "translation": [0, 0, 0], "rotation": [0, 0, 0]}],
 "gravity": [0, 0, -9.81]}"#;
    let (code, stdout, stderr) = run(text);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["converged"], true);
    let f = &v["clamps"][0]["force"];
    let fz = f[2].as_f64().unwrap();
    let weight = 0.3 * 9.81;
    assert!(
        (fz.abs() - weight).abs() < 1e-3 * weight,
        "{f} against {weight} N"
    );
}

#[test]
fn missing_file_is_bad_input() {
    let out = layup()
        .args(["simulate", "/nonexistent/s.json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// A solve stopped before it converged exits with code 1 and no shape; when the mesh's edges are
/// longer than the sheet's bending length (B / (ρ_A·g))^(1/3) the message says so and suggests
/// half that length, both computed here from the scenario's material.
#[test]
fn an_unconverged_solve_on_a_mesh_coarser_than_the_bending_length_says_so() {
    // B = 1e-6 N·m, 0.3 kg/m², g = 9.81 m/s²: bending length (1e-6 / 2.943)^(1/3) = 6.98 mm.
    let bending_m: f64 = (1e-6f64 / (0.3 * 9.81)).cbrt();
    let scenario = |edge_m: f64| {
        format!(
            r#"{{"ply": {{"outline": [[0, 0], [0.3, 0], [0.3, 0.2], [0, 0.2]], "edge_length": {edge_m}}},
 "material": {{"areal_density": 0.3, "thickness": 2.5e-4,
              "membrane": {{"young": 4e9, "poisson": 0.3}}, "bending_rigidity": 1e-6}},
 "clamps": [{{"region": [[-0.01, -0.01], [0.03, -0.01], [0.03, 0.21], [-0.01, 0.21]],
             "translation": [0, 0, 0.2], "rotation": [0, 0, 0]}}],
 "gravity": [0, 0, -9.81], "solver": {{"max_iterations": 2}}}}"#
        )
    };
    let (code, stdout, stderr) = run(&scenario(0.03));
    assert_eq!(code, 1, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["converged"], false);
    assert!(v["vertices"].is_null());
    assert!(stderr.contains("did not converge"), "{stderr}");
    let expected = format!("bending length (B / (areal density · g))^(1/3) = {bending_m:.4} m");
    assert!(stderr.contains(&expected), "{stderr} lacks {expected}");
    assert!(stderr.contains(&format!("ply.edge_length ≤ {:.4} m", 0.5 * bending_m)));
    // A mesh finer than the bending length: the same stop, no such hint.
    let (code, _, stderr) = run(&scenario(0.006));
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("did not converge"), "{stderr}");
    assert!(!stderr.contains("bending length"), "{stderr}");
}

/// A ply only a couple of edges across cannot bend without stretching its few triangles: the
/// message gives its width 2·area/perimeter (a 0.6 m × 0.05 m strip: 0.06 / 1.3 = 0.0462 m) and
/// suggests a quarter of it; a budget-limited stop names `solver.max_iterations`.
#[test]
fn an_unconverged_solve_on_a_ply_few_edges_across_says_so() {
    let scenario = |edge_m: f64| {
        format!(
            r#"{{"ply": {{"outline": [[0, 0], [0.6, 0], [0.6, 0.05], [0, 0.05]], "edge_length": {edge_m}}},
 "material": {{"areal_density": 0.15, "thickness": 1.2e-3,
              "membrane": {{"young": 2.8e10, "poisson": 0.3}}, "bending_rigidity": 3.8e-3}},
 "clamps": [{{"region": [[-0.01, -0.01], [0.03, -0.01], [0.03, 0.06], [-0.01, 0.06]],
             "translation": [0, 0, 0.5], "rotation": [0, 0, 0]}}],
 "gravity": [0, 0, -9.81], "solver": {{"max_iterations": 2}}}}"#
        )
    };
    let width_m: f64 = 2.0 * 0.6 * 0.05 / 1.3;
    let (code, _, stderr) = run(&scenario(0.075));
    assert_eq!(code, 1, "{stderr}");
    let expected = format!("width 2·area/perimeter = {width_m:.4} m");
    assert!(stderr.contains(&expected), "{stderr} lacks {expected}");
    assert!(stderr.contains(&format!("ply.edge_length ≤ {:.4} m", 0.25 * width_m)));
    assert!(stderr.contains("budget of 2 Newton iterations"), "{stderr}");
    // Ten edges across: the same stop, no such hint.
    let (code, _, stderr) = run(&scenario(0.005));
    assert_eq!(code, 1, "{stderr}");
    assert!(!stderr.contains("edges across"), "{stderr}");
}

/// Clamps farther apart than the sheet reaches: the message names them and the least stretch.
/// A 1 m strip held over u ≤ 0.01 m and u ≥ 0.99 m (the mesh conforms to the regions, so
/// vertices sit on u = 0.01 and 0.99 m), the far clamp pulled 0.2 m along it: held vertices
/// 0.98 m apart along the straight edge end up 1.18 m apart, 0.2 / 0.98 = 20.41 %.
#[test]
fn an_unconverged_solve_names_clamps_farther_apart_than_the_sheet_reaches() {
    let scenario = |dx_m: f64| {
        format!(
            r#"{{"ply": {{"outline": [[0, 0], [1, 0], [1, 0.1], [0, 0.1]], "edge_length": 0.05}},
 "material": {{"areal_density": 0.3, "thickness": 2.5e-4,
              "membrane": {{"young": 4e9, "poisson": 0.3}}, "bending_rigidity": 1e-3}},
 "clamps": [{{"region": [[-0.01, -0.01], [0.01, -0.01], [0.01, 0.11], [-0.01, 0.11]],
             "translation": [0, 0, 0.5], "rotation": [0, 0, 0]}},
            {{"region": [[0.99, -0.01], [1.01, -0.01], [1.01, 0.11], [0.99, 0.11]],
             "translation": [{dx_m}, 0, 0.5], "rotation": [0, 0, 0]}}],
 "gravity": [0, 0, -9.81], "solver": {{"max_iterations": 2}}}}"#
        )
    };
    let (code, _, stderr) = run(&scenario(0.2));
    assert_eq!(code, 1, "{stderr}");
    let expected = format!(
        "clamps[0] and clamps[1] hold vertices {:.4} m apart that lie at most {:.4} m apart along the ply: the sheet must stretch by at least {:.2} %",
        0.98 + 0.2,
        0.98,
        100.0 * 0.2 / 0.98
    );
    assert!(stderr.contains(&expected), "{stderr} lacks {expected}");
    // Pushed together instead: the sheet can bend, nothing forced.
    let (code, _, stderr) = run(&scenario(-0.2));
    assert_eq!(code, 1, "{stderr}");
    assert!(!stderr.contains("must stretch"), "{stderr}");
}

/// A membrane far too stiff for its load (E = 1e13 Pa, h = 3 cm: E·h/(1 − ν²) = 3.297e11 N/m,
/// on a 1.37e-4 N strip held 1 m from the origin): the round-off of its forces,
/// ε · 1 m · 32 · 3.297e11 N/m ≈ 2.3e-3 N, is 17 times the weight, so a tolerance at that floor
/// accepted the flat start as an equilibrium (a 0.5 m strip held a twentieth of its weight). The
/// solve must fail and say why.
#[test]
fn a_membrane_too_stiff_for_its_load_is_not_reported_as_settled() {
    let text = GOOD
        .replace("\"young\": 5e8", "\"young\": 1e13")
        .replace("\"thickness\": 3e-4", "\"thickness\": 3e-2")
        .replace(
            "\"gravity\": [0, 0, -9.81]}",
            "\"gravity\": [0, 0, -9.81], \"solver\": {\"max_iterations\": 30}}",
        );
    assert!(text.contains("1e13") && text.contains("3e-2") && text.contains("max_iterations"));
    let (code, stdout, stderr) = run(&text);
    assert_eq!(code, 1, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["converged"], false);
    assert!(v["vertices"].is_null());
    // The tolerance applied is at most 1e-3 of the weight (areal density × area × g).
    let weight = 0.00127 * 0.22 * 0.05 * 9.81;
    assert!(v["tolerance"].as_f64().unwrap() <= 1e-3 * weight * (1.0 + 1e-9));
    assert!(stderr.contains("round-off of the forces"), "{stderr}");
    let stiffness = 1e13 * 3e-2 / (1.0 - 0.3f64 * 0.3);
    assert!(
        stderr.contains(&format!("in-plane stiffness of {stiffness:.3e} N/m")),
        "{stderr}"
    );
    let floor = f64::EPSILON * 32.0 * stiffness;
    assert!(
        stderr.contains(&format!("about {floor:.3e} N")),
        "{stderr} lacks {floor:.3e}"
    );
    assert!(stderr.contains(&format!("({weight:.3e} N)")), "{stderr}");
    // The same strip at a prepreg's stiffness settles (no such hint there).
    let (code, _, stderr) = run(GOOD);
    assert_eq!(code, 0, "{stderr}");
}
