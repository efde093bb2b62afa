//! Fishnet draping: net edges keep their length, a plane gives zero shear, a cylinder draped along
//! its rulings nearly zero, and a sphere cap the growing shear of an exact fishnet on a perfect
//! sphere (computed here in closed form by trilateration, independently of the mesh code).

use layup::geometry::surface::height_field;
use layup::geometry::{
    DrapeError, DrapingSource, Fishnet, FishnetParams, MeshOptions, MoldQuery, Point2, Point3,
    Polygon, drape_ply, mesh_ply,
};

fn params(seed: Point3, warp: Point3, cell: f64) -> FishnetParams {
    FishnetParams {
        seed_ply: Point2::zeros(),
        seed_mold: seed,
        warp_direction: warp,
        warp_angle_rad: 0.0,
        cell_m: cell,
        locking_angle_rad: 60f64.to_radians(),
    }
}

/// The ply meshed at `edge_m` (m).
fn ply_mesh(outline: &Polygon, edge_m: f64) -> layup::geometry::PlyMesh {
    mesh_ply(
        outline,
        &[],
        &MeshOptions {
            edge_length_m: edge_m,
            ..MeshOptions::default()
        },
    )
    .unwrap()
}

fn check_edge_lengths(net: &Fishnet, c: f64) -> usize {
    let mut n = 0;
    for ((i, j), p) in net.nodes() {
        for (di, dj) in [(1, 0), (0, 1)] {
            if let Some(q) = net.node(i + di, j + dj) {
                let l = (q - p).norm();
                assert!(
                    (l / c - 1.0).abs() < 1e-6,
                    "edge ({i},{j})+({di},{dj}) has length {l}"
                );
                n += 1;
            }
        }
    }
    n
}

#[test]
fn plane_gives_the_flat_grid_and_zero_shear() {
    let mold = height_field(|x, y| 0.1 + 0.0 * x * y, (-0.5, 0.5), (-0.5, 0.5), 10, 10).unwrap();
    let q = MoldQuery::new(&mold);
    let c = 0.03;
    let w = Point3::new(1.0, 1.0, 0.0).normalize();
    let net = Fishnet::drape(
        &q,
        &params(Point3::new(0.05, -0.02, 0.15), w, c),
        (-10, 10),
        (-10, 10),
    )
    .unwrap();
    assert_eq!(net.len(), 21 * 21);
    let f = Point3::z().cross(&w);
    let seed = Point3::new(0.05, -0.02, 0.1);
    for ((i, j), p) in net.nodes() {
        let exact = seed + (w * i as f64 + f * j as f64) * c;
        assert!(
            (p - exact).norm() < 1e-9,
            "node ({i},{j}) at {p:?}, expected {exact:?}"
        );
        if let Some(s) = net.cell_shear(i, j) {
            assert!(s.abs() < 1e-8);
        }
    }
    assert_eq!(check_edge_lengths(&net, c), 2 * 21 * 20);
}

#[test]
fn cylinder_along_its_rulings_keeps_lengths_and_barely_shears() {
    let r = 0.3;
    let mold = height_field(
        |x, _| (r * r - x * x).sqrt(),
        (-0.27, 0.27),
        (-0.4, 0.4),
        120,
        40,
    )
    .unwrap();
    let q = MoldQuery::new(&mold);
    let c = 0.02;
    let net = Fishnet::drape(
        &q,
        &params(Point3::new(0.0, 0.0, 0.35), Point3::y(), c),
        (-15, 15),
        (-10, 10),
    )
    .unwrap();
    assert!(check_edge_lengths(&net, c) > 1000);
    // Weft walks around the circumference: node (0, j) sits at arc ≈ j·c (chord c each).
    let p = net.node(0, 10).unwrap();
    let arc = r * p.x.abs().atan2(p.z);
    let exact_arc = 10.0 * 2.0 * r * (c / (2.0 * r)).asin();
    assert!((arc - exact_arc).abs() < 2e-3, "arc {arc} vs {exact_arc}");
    let mut worst: f64 = 0.0;
    for ((i, j), _) in net.nodes() {
        if let Some(s) = net.cell_shear(i, j) {
            worst = worst.max(s.abs());
        }
    }
    assert!(
        worst.to_degrees() < 0.5,
        "developable surface sheared {}°",
        worst.to_degrees()
    );
}

/// Exact fishnet on the sphere |x| = R, seed at the pole, warp along x: generators are great
/// circles, every other node the trilateration of |X − A| = |X − B| = c, |X| = R away from D.
fn exact_sphere_net(r: f64, c: f64, n: i32) -> std::collections::HashMap<(i32, i32), Point3> {
    let phi = 2.0 * (c / (2.0 * r)).asin();
    let mut m = std::collections::HashMap::new();
    for k in -n..=n {
        let a = k as f64 * phi;
        m.insert((k, 0), Point3::new(r * a.sin(), 0.0, r * a.cos()));
        m.insert((0, k), Point3::new(0.0, r * a.sin(), r * a.cos()));
    }
    for (si, sj) in [(1, 1), (-1, 1), (1, -1), (-1, -1)] {
        for b in 1..=n {
            for a in 1..=n {
                let (i, j) = (si * a, sj * b);
                let pa = m[&(i - si, j)];
                let pb = m[&(i, j - sj)];
                let pd = m[&(i - si, j - sj)];
                let k = r * r - 0.5 * c * c;
                // X = α A + β B + γ (A × B); X·A = X·B = k.
                let (aa, ab, bb) = (pa.dot(&pa), pa.dot(&pb), pb.dot(&pb));
                let det = aa * bb - ab * ab;
                let alpha = (k * bb - k * ab) / det;
                let beta = (aa * k - ab * k) / det;
                let base = pa * alpha + pb * beta;
                let n3 = pa.cross(&pb);
                let g = ((r * r - base.norm_squared()) / n3.norm_squared()).sqrt();
                let x1 = base + n3 * g;
                let x2 = base - n3 * g;
                let x = if (x1 - pd).norm() > (x2 - pd).norm() {
                    x1
                } else {
                    x2
                };
                m.insert((i, j), x);
            }
        }
    }
    m
}

#[test]
fn sphere_cap_shear_grows_away_from_the_seed_as_on_the_exact_sphere() {
    let r = 0.5;
    let mold = height_field(
        |x, y| (r * r - x * x - y * y).sqrt(),
        (-0.3, 0.3),
        (-0.3, 0.3),
        150,
        150,
    )
    .unwrap();
    let q = MoldQuery::new(&mold);
    let c = 0.025;
    let n = 8;
    let net = Fishnet::drape(
        &q,
        &params(Point3::new(0.0, 0.0, 0.6), Point3::x(), c),
        (-n, n),
        (-n, n),
    )
    .unwrap();
    check_edge_lengths(&net, c);
    let exact = exact_sphere_net(r, c, n);
    let shear_exact = |i: i32, j: i32| {
        let o = exact[&(i, j)];
        let a = exact[&(i + 1, j)] - o;
        let b = exact[&(i, j + 1)] - o;
        std::f64::consts::FRAC_PI_2 - (a.dot(&b) / (a.norm() * b.norm())).acos()
    };
    let mut prev = -1.0;
    for k in 0..n - 1 {
        let s = net.shear_at(k, k).unwrap();
        let e = shear_exact(k, k);
        assert!(
            (s - e).abs().to_degrees() < 0.5,
            "shear at ({k},{k}): {}° vs exact {}°",
            s.to_degrees(),
            e.to_degrees()
        );
        assert!(s > prev, "shear must grow along the diagonal");
        prev = s;
    }
    // Near the generators the net is unsheared; far out along the diagonal clearly sheared.
    assert!(net.shear_at(0, 0).unwrap().abs().to_degrees() < 0.2);
    assert!(
        prev.to_degrees() > 5.0,
        "diagonal shear {}°",
        prev.to_degrees()
    );
}

#[test]
fn a_ply_larger_than_the_mold_or_too_curved_is_rejected() {
    let mold = height_field(|_, _| 0.0, (-0.2, 0.2), (-0.2, 0.2), 4, 4).unwrap();
    let q = MoldQuery::new(&mold);
    let outline = Polygon::rectangle(-0.3, -0.1, 0.1, 0.1).unwrap();
    let mesh = ply_mesh(&outline, 0.05);
    let src = DrapingSource::Fishnet(params(Point3::zeros(), Point3::x(), 0.02));
    match drape_ply(&mesh, &q, &src) {
        Err(DrapeError::OffMold { u, .. }) => assert!(u < -0.19, "u = {u}"),
        other => panic!("expected OffMold, got {other:?}"),
    }
    // A tight sphere locks: shear beyond 20° is refused, naming where.
    let r = 0.2;
    let mold = height_field(
        |x, y| (r * r - x * x - y * y).max(0.0).sqrt(),
        (-0.19, 0.19),
        (-0.19, 0.19),
        76,
        76,
    )
    .unwrap();
    let q = MoldQuery::new(&mold);
    let outline = Polygon::rectangle(-0.12, -0.12, 0.12, 0.12).unwrap();
    let mesh = ply_mesh(&outline, 0.03);
    let mut p = params(Point3::new(0.0, 0.0, 0.22), Point3::x(), 0.02);
    p.locking_angle_rad = 20f64.to_radians();
    match drape_ply(&mesh, &q, &DrapingSource::Fishnet(p)) {
        Err(DrapeError::Locking {
            shear_deg,
            limit_deg,
            ..
        }) => assert!(shear_deg > limit_deg),
        other => panic!("expected Locking, got {other:?}"),
    }
}

#[test]
fn supplied_samples_interpolate_onto_the_mold() {
    let mold = height_field(|x, _| 0.2 * x, (-0.5, 0.5), (-0.5, 0.5), 10, 10).unwrap();
    let q = MoldQuery::new(&mold);
    // Exact map of a flat sheet onto the inclined plane z = 0.2 x: (u, v) ↦ (u cosθ, v, u sinθ).
    let th = 0.2f64.atan();
    let map = |u: f64, v: f64| Point3::new(u * th.cos(), v, u * th.sin());
    let mut uv = Vec::new();
    let mut xyz = Vec::new();
    for i in 0..=4 {
        for j in 0..=4 {
            let (u, v) = (-0.4 + 0.2 * i as f64, -0.3 + 0.15 * j as f64);
            uv.push(Point2::new(u, v));
            xyz.push(map(u, v));
        }
    }
    let outline = Polygon::rectangle(-0.35, -0.25, 0.35, 0.25).unwrap();
    let mesh = ply_mesh(&outline, 0.05);
    let dm = drape_ply(
        &mesh,
        &q,
        &DrapingSource::Samples {
            uv: uv.clone(),
            xyz: xyz.clone(),
        },
    )
    .unwrap();
    for (r, t) in mesh.rest.iter().zip(&dm.targets) {
        assert!((t - map(r.x, r.y)).norm() < 1e-9);
    }
    assert!(dm.max_edge_strain(&mesh) < 1e-9);
    // A ply reaching outside the samples is refused.
    let big = Polygon::rectangle(-0.45, -0.25, 0.35, 0.25).unwrap();
    let mesh = ply_mesh(&big, 0.05);
    assert!(matches!(
        drape_ply(&mesh, &q, &DrapingSource::Samples { uv, xyz }),
        Err(DrapeError::OffMold { .. })
    ));
}
