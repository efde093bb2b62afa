//! JOB files: the shipped example parts are the generator's output and load; bad zones, meshes
//! and draping are rejected naming the field; the CLI maps them to exit code 2.

use std::process::Command;

use layup::catalog::example_parts;
use layup::geometry::to_stl_binary;
use layup::input::{JobDoc, mold_from_bytes};

fn layup() -> Command {
    Command::new(env!("CARGO_BIN_EXE_layup"))
}

#[test]
fn shipped_example_parts_are_the_generated_ones_and_load() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/parts");
    for p in example_parts() {
        let stl = std::fs::read(format!("{dir}/{}.stl", p.name)).unwrap();
        assert!(
            stl == to_stl_binary(&p.mold, &format!("layup-planner example {}", p.name)),
            "{}.stl is stale: run `layup example-parts`",
            p.name
        );
        let text = std::fs::read_to_string(format!("{dir}/{}.json", p.name)).unwrap();
        let shipped: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(
            shipped,
            serde_json::to_value(&p.job).unwrap(),
            "{}.json is stale",
            p.name
        );
        // The STL read back is the mold the job is built on.
        let mold = mold_from_bytes(&stl, "x.stl", None, None, &Default::default()).unwrap();
        let job = JobDoc::from_json(&text).unwrap().build(mold).unwrap();
        let n_zones = job.part.zone_count();
        assert_eq!(
            n_zones,
            match p.name {
                "part_a" => 9,
                "part_b" => 6,
                _ => 8,
            }
        );
        assert!(job.part.assignment.vertices.iter().all(|v| !v.is_empty()));
        // Draped targets lie on the mold.
        for t in &job.part.draping.targets {
            assert!(job.part.mold_query.distance(t) < 1e-9);
        }
    }
}

fn base_job() -> serde_json::Value {
    job_of("part_b")
}

fn job_of(name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(format!(
        "{}/examples/parts/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    serde_json::from_str(&text).unwrap()
}

fn build(job: &serde_json::Value) -> Result<(), layup::input::InputError> {
    built(job).map(|_| ())
}

fn built(job: &serde_json::Value) -> Result<layup::input::Job, layup::input::InputError> {
    let name = job["mold"]["file"]
        .as_str()
        .unwrap()
        .trim_end_matches(".stl")
        .to_string();
    let stl = std::fs::read(format!(
        "{}/examples/parts/{name}.stl",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mold = mold_from_bytes(&stl, "part_b.stl", None, None, &Default::default()).unwrap();
    JobDoc::from_json(&job.to_string())?.build(mold)
}

#[test]
fn bad_zones_are_rejected_naming_the_zone() {
    let mut j = base_job();
    j["zones"][2]["region"] =
        serde_json::json!([[0.3, 0.0], [0.55, 0.0], [0.55, 0.36], [0.3, 0.36]]);
    let e = build(&j).unwrap_err();
    assert!(
        e.field == "zones[2].region" && e.reason.contains("overlap"),
        "{e}"
    );

    let mut j = base_job();
    j["zones"][0]["region"] =
        serde_json::json!([[-0.1, 0.0], [0.1667, 0.0], [0.1667, 0.36], [-0.1, 0.36]]);
    let e = build(&j).unwrap_err();
    assert!(
        e.field == "zones[0].region" && e.reason.contains("outside"),
        "{e}"
    );

    let mut j = base_job();
    j["zones"].as_array_mut().unwrap().remove(3);
    let e = build(&j).unwrap_err();
    assert!(e.field == "zones" && e.reason.contains("no zone"), "{e}");

    let mut j = base_job();
    j["zones"][1]["direction"] = serde_json::json!([0.0, 0.0]);
    assert_eq!(build(&j).unwrap_err().field, "zones[1].direction");

    let mut j = base_job();
    j["zones"][1]["region"] = serde_json::json!([[0.2, 0.0], [0.3, 0.1], [0.2, 0.1], [0.3, 0.0]]);
    assert_eq!(build(&j).unwrap_err().field, "zones[1].region");
}

#[test]
fn bad_draping_robots_and_limits_are_rejected_naming_the_field() {
    let mut j = base_job();
    j["draping"]["seed_mold"] = serde_json::json!([-0.5, 0.0, 3.0]);
    assert_eq!(build(&j).unwrap_err().field, "draping.seed_mold");

    // The dome's flank shears the fibres by ~4°: a 2° locking angle cannot drape it.
    let mut j = job_of("part_c");
    j["draping"]["locking_angle_deg"] = serde_json::json!(2.0);
    let e = build(&j).unwrap_err();
    assert!(e.field == "draping" && e.reason.contains("locking"), "{e}");

    let mut j = base_job();
    j["robots"][1]["model"] = serde_json::json!("abb-irb");
    assert_eq!(build(&j).unwrap_err().field, "robots[1].model");

    let mut j = base_job();
    j["limits"]["max_droop_m"] = serde_json::json!(-1.0);
    assert_eq!(build(&j).unwrap_err().field, "limits.max_droop_m");

    let mut j = base_job();
    j["limits"]["min_arm_clearance_m"] = serde_json::json!(-0.01);
    assert_eq!(build(&j).unwrap_err().field, "limits.min_arm_clearance_m");

    // The arms' bodies: radii in [0, 0.5] m; 0 is allowed (leaves the part out).
    for (key, bad) in [("link_radius", -0.01), ("tool_radius", 0.6)] {
        let mut j = base_job();
        j["robots"][1][key] = serde_json::json!(bad);
        let e = build(&j).unwrap_err();
        assert_eq!(e.field, format!("robots[1].{key}"), "{e}");
        j["robots"][1][key] = serde_json::json!(0.0);
        assert!(build(&j).is_ok());
    }

    let mut j = base_job();
    j["limits"]["max_drop_m"] = serde_json::json!(1.0);
    let e = build(&j).unwrap_err();
    assert!(
        e.field.starts_with("limits") && e.reason.contains("unknown field"),
        "{e}"
    );

    let mut j = base_job();
    j["ply"]["edge_length"] = serde_json::json!(0.0);
    assert_eq!(build(&j).unwrap_err().field, "ply.edge_length");

    // Numbers no cell has (a unit error, or garbage) are refused naming the field, rather than
    // planned into "no feasible plan" or a misleading geometric complaint.
    let mut j = base_job();
    j["robots"][0]["base"]["position"][0] = serde_json::json!(1e300);
    assert_eq!(build(&j).unwrap_err().field, "robots[0].base.position[0]");
    let mut j = base_job();
    j["robots"][1]["base"]["rotation"] = serde_json::json!([0.0, 0.0, 1e300]);
    assert_eq!(build(&j).unwrap_err().field, "robots[1].base.rotation[2]");
    let mut j = base_job();
    j["ply"]["outline"][1][0] = serde_json::json!(1e300);
    let e = build(&j).unwrap_err();
    assert!(
        e.field == "ply.outline" && e.reason.contains("point 1"),
        "{e}"
    );
    let mut j = base_job();
    j["gravity"] = serde_json::json!([0.0, 0.0, -1e300]);
    assert_eq!(build(&j).unwrap_err().field, "gravity");
    // A stiff plate is blamed on its bending rigidity, not on its membrane.
    let mut j = base_job();
    j["material"]["bending_rigidity"] = serde_json::json!(1e300);
    assert_eq!(build(&j).unwrap_err().field, "material.bending_rigidity");
    // Material values no sheet has are refused naming the field (an areal density of 1e300 or a
    // thickness of 1e-300 planned into "no feasible plan" before); heavy or thick sheets within
    // the bounds are still accepted.
    for (path, bad, good) in [
        (&["material", "areal_density"][..], 1e300, 20.0),
        (&["material", "thickness"][..], 1e-300, 0.002),
        (&["material", "thickness"][..], 2.0, 0.002),
        (&["material", "membrane", "e1"][..], 1e300, 2e11),
    ] {
        let mut j = base_job();
        let mut at = &mut j;
        for k in path {
            at = &mut at[*k];
        }
        *at = serde_json::json!(bad);
        let e = build(&j).unwrap_err();
        assert_eq!(e.field, path.join("."), "{e}");
        let mut at = &mut j;
        for k in path {
            at = &mut at[*k];
        }
        *at = serde_json::json!(good);
        assert!(
            build(&j).is_ok(),
            "{path:?} = {good}: {:?}",
            build(&j).err()
        );
    }
    let mut j = base_job();
    let areal = j["material"]["areal_density"].take();
    assert!(areal.is_number(), "the base job gives areal_density");
    j["material"]
        .as_object_mut()
        .unwrap()
        .remove("areal_density");
    j["material"]["density"] = serde_json::json!(1e300);
    assert_eq!(build(&j).unwrap_err().field, "material.density");
}

/// A mold file's winding does not matter: part B's hat (an open surface) with every triangle
/// flipped, or every third one (an STL soup whose exporter disagreed with itself), is the same
/// mold facing up, and the job built on it drapes the ply onto the same targets. (A mold wound
/// downwards had every state colliding, and the fishnet laid the ply mirrored.)
#[test]
fn a_mold_wound_either_way_faces_up() {
    use layup::geometry::{Mold, MoldLimits};
    use std::collections::HashMap;
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/parts");
    let stl = std::fs::read(format!("{dir}/part_b.stl")).unwrap();
    let mold = mold_from_bytes(&stl, "x.stl", None, None, &Default::default()).unwrap();
    assert_eq!(mold.reoriented_triangles(), 0, "the shipped mold faces up");
    let text = std::fs::read_to_string(format!("{dir}/part_b.json")).unwrap();
    let reference = JobDoc::from_json(&text)
        .unwrap()
        .build(mold.clone())
        .unwrap();
    for every in [1, 3] {
        let triangles: Vec<[usize; 3]> = mold
            .triangles()
            .iter()
            .enumerate()
            .map(|(k, &[a, b, c])| if k % every == 0 { [a, c, b] } else { [a, b, c] })
            .collect();
        let flipped = triangles.iter().step_by(every).count();
        let turned =
            Mold::new(mold.vertices().to_vec(), triangles, &MoldLimits::default()).unwrap();
        assert_eq!(turned.reoriented_triangles(), flipped);
        // Every triangle (found by its corners) has the shipped mold's normal.
        let normals = |m: &Mold| -> HashMap<Vec<u64>, [f64; 3]> {
            let v = m.vertices();
            m.triangles()
                .iter()
                .map(|&[a, b, c]| {
                    let mut key: Vec<u64> = [a, b, c]
                        .iter()
                        .flat_map(|&i| v[i].iter().map(|x| x.to_bits()).collect::<Vec<_>>())
                        .collect();
                    key.sort_unstable();
                    let n = (v[b] - v[a]).cross(&(v[c] - v[a]));
                    (key, [n.x, n.y, n.z])
                })
                .collect()
        };
        let (want, got) = (normals(&mold), normals(&turned));
        assert_eq!(want.len(), got.len());
        let wrong = want.iter().filter(|(k, n)| got.get(*k) != Some(n)).count();
        assert_eq!(
            wrong, 0,
            "{wrong} triangles face another way (every {every})"
        );
        let job = JobDoc::from_json(&text).unwrap().build(turned).unwrap();
        let far = reference
            .part
            .draping
            .targets
            .iter()
            .zip(&job.part.draping.targets)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(far < 1e-12, "draped targets moved by {far} m");
    }
}

#[test]
fn cli_validate_and_robot_commands() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/parts");
    let out = layup()
        .args(["validate", &format!("{dir}/part_b.json")])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["zones"].as_array().unwrap().len(), 6);

    // A job whose mold file is missing: exit 2 naming mold.file.
    let tmp = std::env::temp_dir().join(format!("layup-job-{}.json", std::process::id()));
    let mut j = base_job();
    j["mold"]["file"] = serde_json::json!("nowhere.stl");
    std::fs::write(&tmp, j.to_string()).unwrap();
    let out = layup()
        .args(["validate", tmp.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("mold.file"));
    std::fs::remove_file(&tmp).ok();

    let out = layup()
        .args([
            "robot", "fk", "ur10", "0", "-1.2", "1.3", "-1.6", "-1.57", "0",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((v["manipulability"].as_f64().unwrap() - 0.305968).abs() < 1e-5);
    let p = &v["position"];
    let rv = &v["rotation_vector"];
    // Round trip through `ik`.
    let args: Vec<String> = [&p[0], &p[1], &p[2], &rv[0], &rv[1], &rv[2]]
        .iter()
        .map(|x| x.as_f64().unwrap().to_string())
        .collect();
    let mut cmd = layup();
    cmd.args(["robot", "ik", "ur10", "--pose"]).args(&args);
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let w: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(w["reachable"], true);
    assert!(w["position_error_m"].as_f64().unwrap() < 1e-6);

    let out = layup()
        .args(["robot", "fk", "puma560", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = layup()
        .args([
            "robot",
            "ik",
            "kuka-iiwa7",
            "--pose",
            "5",
            "0",
            "0",
            "0",
            "0",
            "0",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
}

/// Every property the example jobs use is declared in the JSON Schema, the schema's required
/// top-level fields are present, and the schema's `additionalProperties: false` objects name
/// every field the parser accepts (checked by feeding each declared field back to the parser).
#[test]
fn json_schema_describes_the_job_format() {
    let schema: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/schemas/job.schema.json"
        ))
        .unwrap(),
    )
    .unwrap();
    let props = schema["properties"].as_object().unwrap();
    for name in ["part_a", "part_b", "part_c"] {
        let job = job_of(name);
        for (k, v) in job.as_object().unwrap() {
            assert!(
                props.contains_key(k),
                "{name}: `{k}` missing from the schema"
            );
            if let (Some(obj), Some(sp)) = (v.as_object(), props[k].get("properties")) {
                for kk in obj.keys() {
                    assert!(
                        sp.get(kk).is_some(),
                        "{name}: `{k}.{kk}` missing from the schema"
                    );
                }
            }
        }
        for r in schema["required"].as_array().unwrap() {
            assert!(job.get(r.as_str().unwrap()).is_some());
        }
    }
    // Monitor: every setting the parser has is in the schema, with its default.
    let defaults = serde_json::to_value(layup::monitor::MonitorParams::default()).unwrap();
    for (k, v) in defaults.as_object().unwrap() {
        let declared = &props["monitor"]["properties"][k];
        assert!(declared.is_object(), "monitor.{k} missing from the schema");
        assert_eq!(
            declared["default"]
                .as_f64()
                .map(|d| (d - v.as_f64().unwrap()).abs() < 1e-12),
            v.as_f64().map(|_| true),
            "monitor.{k}: schema default {} against {v}",
            declared["default"]
        );
    }
    // Limits and search: every schema field is accepted by the parser.
    for section in ["limits", "search", "monitor"] {
        for (k, _) in props[section]["properties"].as_object().unwrap() {
            let mut j = base_job();
            let value = match (section, k.as_str()) {
                ("search", "lift_fractions") => serde_json::json!([0.3]),
                ("search", "chord_ratios") => serde_json::json!([0.99, 0.9]),
                ("search", "exhaustive") => serde_json::json!(false),
                ("search", "bending") => serde_json::json!("hhj"),
                ("search", "fraction") => serde_json::json!(0.05),
                ("search", "material_branch") => serde_json::json!(0.1),
                ("monitor", "gain_scales") => serde_json::json!([1.0]),
                ("monitor", "min_coverage") => serde_json::json!(0.5),
                ("monitor", "halt_factor") => serde_json::json!(2.0),
                ("monitor", k) if k.contains("halt") => serde_json::json!(0.9),
                ("monitor", _) => serde_json::json!(0.01),
                _ => serde_json::json!(1.0),
            };
            j[section] = serde_json::json!({ k.clone(): value });
            let r = build(&j);
            assert!(r.is_ok(), "{section}.{k}: {:?}", r.err());
        }
    }
}

#[test]
fn search_joint_speed_fraction_is_a_fraction_of_the_published_speeds() {
    for bad in [
        serde_json::json!(0),
        serde_json::json!(1.5),
        serde_json::json!(-0.5),
    ] {
        let mut j = base_job();
        j["search"]["joint_speed_fraction"] = bad.clone();
        let e = build(&j).unwrap_err();
        assert_eq!(e.field, "search.joint_speed_fraction", "{bad}: {e}");
    }
    assert_eq!(built(&base_job()).unwrap().search.joint_speed_fraction, 1.0);
    let mut j = base_job();
    j["search"]["joint_speed_fraction"] = serde_json::json!(0.3);
    assert_eq!(built(&j).unwrap().search.joint_speed_fraction, 0.3);
}

#[test]
fn search_material_branch_is_checked_and_defaults_to_the_monitors_halt_limit() {
    for bad in [serde_json::json!(-0.01), serde_json::json!(0.6)] {
        let mut j = base_job();
        j["search"]["material_branch"] = bad.clone();
        let e = build(&j).unwrap_err();
        assert_eq!(e.field, "search.material_branch", "{bad}: {e}");
        assert!(e.reason.contains("[0, 0.5]"), "{e}");
    }
    let mut j = base_job();
    j["search"]["material_branch"] = serde_json::json!("much");
    assert!(build(&j).is_err());
    let j = base_job();
    assert_eq!(built(&j).unwrap().search.material_branch_rel, None);
    let mut j = base_job();
    j["search"]["material_branch"] = serde_json::json!(0);
    assert_eq!(built(&j).unwrap().search.material_branch_rel, Some(0.0));
}

#[test]
fn search_warm_start_within_is_checked() {
    let mut j = base_job();
    j["search"]["warm_start_within"] = serde_json::json!(-0.01);
    let e = build(&j).unwrap_err();
    assert_eq!(e.field, "search.warm_start_within", "{e}");
    let mut j = base_job();
    j["search"]["warm_start_within"] = serde_json::json!(0.05);
    assert!(build(&j).is_ok());
}

#[test]
fn search_bending_is_checked() {
    let mut j = base_job();
    j["search"]["bending"] = serde_json::json!("plate");
    let e = build(&j).unwrap_err();
    assert_eq!(e.field, "search.bending", "{e}");
    for ok in ["edge", "hhj"] {
        let mut j = base_job();
        j["search"]["bending"] = serde_json::json!(ok);
        assert!(build(&j).is_ok(), "{ok}");
    }
}

#[test]
fn search_time_limit_is_checked() {
    for bad in [0.5, -1.0, 2e6] {
        let mut j = base_job();
        j["search"]["time_limit"] = serde_json::json!(bad);
        let e = build(&j).unwrap_err();
        assert_eq!(e.field, "search.time_limit", "{bad}: {e}");
    }
    let mut j = base_job();
    j["search"]["time_limit"] = serde_json::json!(600);
    assert!(build(&j).is_ok());
}

/// An inline mold whose triangle indices a client wrote as floats (`0.0`, as JSON Schema's
/// integers allow) is the same mold; a fractional index is refused naming the mold.
#[test]
fn inline_mold_indices_may_be_integral_floats() {
    use layup::input::mold_inline;
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/table_job.json"
    ))
    .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let ints = mold_inline(&JobDoc::from_json(&text).unwrap().mold, &Default::default())
        .unwrap()
        .unwrap();
    v["mold"]["triangles"] = serde_json::json!([[0.0, 1.0, 2.0], [0.0, 2.0, 3.0]]);
    let floats = mold_inline(
        &JobDoc::from_json(&v.to_string()).unwrap().mold,
        &Default::default(),
    )
    .unwrap()
    .unwrap();
    assert_eq!(floats.triangles(), ints.triangles());
    v["mold"]["triangles"] = serde_json::json!([[0, 1.5, 2], [0, 2, 3]]);
    let e = JobDoc::from_json(&v.to_string()).err().unwrap();
    assert!(e.field.starts_with("mold"), "{e}");
    assert!(e.to_string().contains("1.5"), "{e}");
}

/// Documents told apart by their keys (the mold, the draping, the membrane) name the field at
/// fault inside them, not only the document: `mold.vertices[1][1]`, not `mold` with "data did
/// not match any variant".
#[test]
fn errors_inside_the_mold_draping_and_membrane_name_the_inner_field() {
    let parse = |j: &serde_json::Value| JobDoc::from_json(&j.to_string()).unwrap_err();
    let inline = |j: &mut serde_json::Value| {
        j["mold"] = serde_json::json!({
            "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
            "triangles": [[0, 1, 2], [0, 2, 3]]
        });
    };
    let mut j = base_job();
    inline(&mut j);
    j["mold"]["vertices"][1][1] = serde_json::json!({"a": 1});
    let e = parse(&j);
    assert!(
        e.field == "mold.vertices[1][1]" && e.reason.contains("expected f64"),
        "{e}"
    );
    let mut j = base_job();
    inline(&mut j);
    j["mold"]["triangles"][1][0] = serde_json::json!(-1e308);
    let e = parse(&j);
    assert_eq!(e.field, "mold.triangles[1][0]", "{e}");
    assert!(e.reason.contains("-1e308 is not an integer"), "{e}");
    let mut j = base_job();
    j["mold"]["shape"] = serde_json::json!("x");
    let e = parse(&j);
    assert!(
        e.field == "mold.shape" && e.reason.contains("unknown field `shape`"),
        "{e}"
    );

    let mut j = base_job();
    j["draping"]["seed_mold"] = serde_json::json!(0.5);
    let e = parse(&j);
    assert!(
        e.field == "draping.seed_mold" && e.reason.contains("expected an array of length 3"),
        "{e}"
    );
    let mut j = base_job();
    j["draping"]["warp_direction"][1] = serde_json::json!([]);
    assert_eq!(parse(&j).field, "draping.warp_direction[1]");
    let mut j = base_job();
    j["draping"]["seed"] = serde_json::json!(1);
    let e = parse(&j);
    assert!(
        e.field == "draping.seed" && e.reason.contains("unknown field `seed`"),
        "{e}"
    );
    let mut j = base_job();
    j["draping"] = serde_json::json!({"samples": {"uv": [[0, 0]], "xyz": "no"}});
    assert_eq!(parse(&j).field, "draping.samples.xyz");
    let mut j = base_job();
    j["draping"] = serde_json::json!(3);
    let e = parse(&j);
    assert!(
        e.field == "draping" && e.reason.contains("expected an object"),
        "{e}"
    );

    // Part B's ply is orthotropic: its membrane keys are e1, e2, nu12, g12, angle.
    let mut j = base_job();
    j["material"]["membrane"]["g12"] = serde_json::json!("stiff");
    assert_eq!(parse(&j).field, "material.membrane.g12");
    let mut j = base_job();
    j["material"]["membrane"]["young"] = serde_json::json!(1e9);
    let e = parse(&j);
    assert!(
        e.field == "material.membrane" && e.reason.contains("not both"),
        "isotropic and orthotropic keys at once: {e}"
    );
    let mut j = base_job();
    j["material"]["membrane"] = serde_json::json!({"young": 5e8});
    let e = parse(&j);
    assert!(
        e.field == "material.membrane" && e.reason.contains("missing field `poisson`"),
        "{e}"
    );
    let mut j = base_job();
    j["material"]["membrane"] = serde_json::json!({"stiffness": 5e8});
    let e = parse(&j);
    assert!(
        e.field == "material.membrane" && e.reason.contains("young"),
        "{e}"
    );
}

/// `robots[k].home_joints`: for every robot or none, one finite angle per joint within the
/// joint limits, and the robots standing there clear of the mold and each other — each refusal
/// naming the field. The table example's robot 1 with its shoulder lowered by 0.3 rad and its
/// base turned to the table puts its flange (by the forward kinematics, here) under the table's
/// plane inside its outline: the arm passes through the table.
#[test]
fn home_joints_are_checked_naming_the_robot() {
    use layup::input::mold_inline;
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/table_job.json"
    ))
    .unwrap();
    let table: serde_json::Value = serde_json::from_str(&text).unwrap();
    let build_table = |j: &serde_json::Value| {
        let jd = JobDoc::from_json(&j.to_string())?;
        let mold = mold_inline(&jd.mold, &Default::default())?.unwrap();
        jd.build(mold)
    };
    let refused = |j: &serde_json::Value| build_table(j).err().expect("refused");
    let upright = {
        let h = std::f64::consts::FRAC_PI_2;
        serde_json::json!([0.0, -h, 0.0, -h, 0.0, 0.0])
    };
    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut j = table.clone();
        for r in j["robots"].as_array_mut().unwrap() {
            r["home_joints"] = upright.clone();
        }
        edit(&mut j);
        j
    };
    let job = build_table(&with(&|_| {})).unwrap();
    assert_eq!(job.homes.as_ref().map(Vec::len), Some(2));
    assert!(build_table(&table).unwrap().homes.is_none());

    let e = refused(&with(&|j| {
        j["robots"][1]
            .as_object_mut()
            .unwrap()
            .remove("home_joints");
    }));
    assert_eq!(e.field, "robots[1].home_joints", "{e}");
    assert!(e.reason.contains("every robot"), "{e}");

    let e = refused(&with(&|j| {
        j["robots"][0]["home_joints"] = serde_json::json!([0.0, 0.0])
    }));
    assert_eq!(e.field, "robots[0].home_joints", "{e}");
    assert!(e.reason.contains("6 joint angles"), "{e}");

    // UR10 joints turn ±2π.
    let e = refused(&with(&|j| {
        j["robots"][1]["home_joints"][2] = serde_json::json!(6.5)
    }));
    assert_eq!(e.field, "robots[1].home_joints[2]", "{e}");
    assert!(e.reason.contains("limits"), "{e}");

    let e = refused(&with(&|j| {
        j["robots"][0]["home_joints"][0] = serde_json::json!("x")
    }));
    assert!(e.field.starts_with("robots"), "{e}");

    let low = [0.0, 0.3, 0.0, 0.0, 0.0, 0.0];
    let robot = &job.robots[1];
    let flange = robot
        .base
        .compose(&layup::robot::forward(&robot.arm, &low))
        .translation;
    assert!(flange.z < 0.0 && (-0.3..0.9).contains(&flange.x) && (-0.3..0.6).contains(&flange.y));
    let e = refused(&with(&|j| {
        j["robots"][1]["home_joints"] = serde_json::json!(low)
    }));
    assert_eq!(e.field, "robots[1].home_joints", "{e}");
    assert!(
        e.reason.contains("the mold") && e.reason.contains("clear"),
        "{e}"
    );

    // The command line: `validate` shows the home angles and where they put the TCP — the
    // upright UR10 stands its shoulder, upper arm, forearm and wrist 2 on end (d1 + a2 + a3 +
    // d5 = 0.1273 + 0.612 + 0.5723 + 0.1157 m, published DH; the flange and the TCP offset then
    // point sideways) — and refuses a home in the table with exit code 2 naming the field.
    let dir = std::env::temp_dir().join(format!("layup-home-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("job.json");
    std::fs::write(&path, with(&|_| {}).to_string()).unwrap();
    let out = layup().args(["validate"]).arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // The table's box, in metres, under the names the API's mold view uses.
    assert_eq!(
        v["mold"]["bounds_min_m"],
        serde_json::json!([-0.3, -0.3, 0.0])
    );
    assert_eq!(
        v["mold"]["bounds_max_m"],
        serde_json::json!([0.9, 0.6, 0.0])
    );
    for r in v["robots"].as_array().unwrap() {
        assert_eq!(r["home_joints"], upright);
        let z = r["home_tcp_m"][2].as_f64().unwrap();
        assert!((z - (0.1273 + 0.612 + 0.5723 + 0.1157)).abs() < 1e-9, "{r}");
    }
    std::fs::write(
        &path,
        with(&|j| j["robots"][1]["home_joints"] = serde_json::json!(low)).to_string(),
    )
    .unwrap();
    let out = layup().args(["validate"]).arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("robots[1].home_joints"));
    std::fs::remove_dir_all(&dir).ok();
}
