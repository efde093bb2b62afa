//! Regression: the Poisson boundary term walked the boundary from a HashMap's keys, so its
//! entries were summed in a different order in every process and solves differed in the last
//! bits (a planning state converged in one run and not in the next). Two processes must agree.

use std::process::Command;

#[test]
fn two_processes_give_bitwise_identical_solves() {
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/hanging_sheet.json");
    let run = || {
        let out = Command::new(env!("CARGO_BIN_EXE_layup"))
            .args(["simulate", scenario])
            .output()
            .unwrap();
        assert!(out.status.success());
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        (
            v["iterations"].clone(),
            v["vertices"].clone(),
            v["residual"].clone(),
        )
    };
    let a = run();
    for _ in 0..3 {
        let b = run();
        assert!(
            b == a,
            "two processes disagree: {} vs {} iterations, residual {} vs {}",
            b.0,
            a.0,
            b.2,
            a.2
        );
    }
}
