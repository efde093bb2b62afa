//! Scratch (not committed): the HHJ energy (edge moments, consistent moment mass) on the
//! small-deflection cantilever.
use layup::input::scenario::Scenario;
use layup::shell::bending;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

#[test]
#[ignore]
fn hhj_cantilever() {
    let path = std::env::var("SC").unwrap();
    let l: f64 = std::env::var("L").unwrap().parse().unwrap();
    let lumped = std::env::var_os("LUMPED").is_some();
    let sc = Scenario::from_json(&std::fs::read_to_string(path).unwrap()).unwrap();
    let b = sc.material.bending_rigidity_nm();
    let q = sc.material.areal_density_kg_m2() * 9.81;
    let mesh = sc.mesh.clone();
    let n = mesh.rest.len();
    let topo = mesh.edge_topology().unwrap();
    let st = bending::stencils(&mesh, &topo);
    // Interior edge index by vertex pair.
    let mut edge_of = std::collections::HashMap::new();
    for (i, s) in st.iter().enumerate() {
        let (a, c) = (s.v[0].min(s.v[1]), s.v[0].max(s.v[1]));
        edge_of.insert((a, c), i);
    }
    let ne = st.len();
    // J: ne x n, unscaled jumps |e|[dn f].
    let mut jm = DMatrix::<f64>::zeros(ne, n);
    for (i, s) in st.iter().enumerate() {
        let r = s.area_m2.sqrt();
        for k in 0..4 {
            jm[(i, s.v[k])] += s.w[k] * r;
        }
    }
    // A: moment mass.
    let mut am = DMatrix::<f64>::zeros(ne, ne);
    let held = |v: usize| mesh.rest[v].x <= 1e-12;
    let rigid_skip = std::env::var_os("KEEP_RIGID").is_none();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if rigid_skip && tri.iter().all(|&v| held(v)) {
            continue;
        }
        let at = mesh.triangle_area(t);
        let mut rows = Matrix3::zeros();
        let mut ids = [None; 3];
        for k in 0..3 {
            let (p, r) = (tri[(k + 1) % 3], tri[(k + 2) % 3]);
            let d = mesh.rest[r] - mesh.rest[p];
            let nn = nalgebra::Vector2::new(d.y, -d.x) / d.norm();
            rows[(k, 0)] = nn.x * nn.x;
            rows[(k, 1)] = nn.y * nn.y;
            rows[(k, 2)] = 2.0 * nn.x * nn.y;
            ids[k] = edge_of.get(&(p.min(r), p.max(r))).copied();
        }
        let inv = rows.try_inverse().unwrap();
        let s: Vec<Vector3<f64>> = (0..3).map(|k| inv.column(k).into_owned()).collect();
        let dot = |a: &Vector3<f64>, c: &Vector3<f64>| a.x * c.x + a.y * c.y + 2.0 * a.z * c.z;
        for i in 0..3 {
            for j in 0..3 {
                if let (Some(ei), Some(ej)) = (ids[i], ids[j]) {
                    am[(ei, ej)] += at * dot(&s[i], &s[j]);
                }
            }
        }
    }
    if lumped {
        // The current model's weights: diagonal (A0 + A1).
        am = DMatrix::from_diagonal(&DVector::from_iterator(ne, st.iter().map(|s| s.area_m2)));
    }
    // Edges inside the rigid region: no jump, no cost; drop them (regularise).
    for i in 0..ne {
        if am[(i, i)] == 0.0 {
            am[(i, i)] = 1.0;
            for c in 0..n {
                jm[(i, c)] = 0.0;
            }
        }
    }
    match std::env::var("LUMP").as_deref() {
        Ok("diag") => am = DMatrix::from_diagonal(&am.diagonal()),
        Ok("rowsum") => {
            let r: Vec<f64> = (0..ne).map(|i| am.row(i).sum()).collect();
            am = DMatrix::from_diagonal(&DVector::from_vec(r));
        }
        Ok("absrow") => {
            let r: Vec<f64> = (0..ne)
                .map(|i| am.row(i).iter().map(|x| x.abs()).sum())
                .collect();
            am = DMatrix::from_diagonal(&DVector::from_vec(r));
        }
        _ => {}
    }
    let chol = am.clone().cholesky().expect("A SPD");
    let ainv_j = chol.solve(&jm);
    let k = jm.transpose() * ainv_j; // n x n
    // Free vertices: u > 0 (clamp region u <= 0 held at 0).
    let free: Vec<usize> = (0..n).filter(|&v| mesh.rest[v].x > 1e-12).collect();
    let mut area = vec![0.0; n];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for &v in tri {
            area[v] += mesh.triangle_area(t) / 3.0;
        }
    }
    let nf = free.len();
    let mut kf = DMatrix::<f64>::zeros(nf, nf);
    let mut rhs = DVector::<f64>::zeros(nf);
    for (i, &a) in free.iter().enumerate() {
        rhs[i] = q * area[a] / b;
        for (j, &c) in free.iter().enumerate() {
            kf[(i, j)] = k[(a, c)];
        }
    }
    let f = kf.lu().solve(&rhs).unwrap();
    let tip: Vec<f64> = free
        .iter()
        .enumerate()
        .filter(|(_, v)| (mesh.rest[**v].x - l).abs() < 1e-9)
        .map(|(i, _)| f[i])
        .collect();
    let d = tip.iter().sum::<f64>() / tip.len() as f64;
    let exact = q * l.powi(4) / (8.0 * b);
    println!("HHJ {:+.3}", 100.0 * (d / exact - 1.0));
}
