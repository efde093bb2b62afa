//! Mold import (STL binary/ASCII, OBJ, PLY ASCII/binary) and validation, and the parry-based
//! spatial queries checked against brute-force references written independently here.

use layup::geometry::{
    LengthUnit, MeshFileError, MeshFormat, Mold, MoldError, MoldLimits, MoldQuery, Point3,
    read_mold, self_contact, to_stl_binary,
};

fn p(x: f64, y: f64, z: f64) -> Point3 {
    Point3::new(x, y, z)
}

/// A height-field mold z = f(x, y) on [x0, x1] × [y0, y1], n × m cells, normals up.
fn height_field(
    f: impl Fn(f64, f64) -> f64,
    x: (f64, f64),
    y: (f64, f64),
    n: usize,
    m: usize,
) -> Mold {
    let mut v = Vec::new();
    for j in 0..=m {
        for i in 0..=n {
            let xi = x.0 + (x.1 - x.0) * i as f64 / n as f64;
            let yj = y.0 + (y.1 - y.0) * j as f64 / m as f64;
            v.push(p(xi, yj, f(xi, yj)));
        }
    }
    let id = |i: usize, j: usize| j * (n + 1) + i;
    let mut t = Vec::new();
    for j in 0..m {
        for i in 0..n {
            t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    Mold::new(v, t, &MoldLimits::default()).unwrap()
}

fn bumpy() -> Mold {
    height_field(
        |x, y| 0.05 * (3.0 * x).sin() * (2.0 * y).cos(),
        (-0.5, 0.5),
        (-0.4, 0.4),
        24,
        20,
    )
}

// ---------- brute-force references ----------

fn point_triangle(q: &Point3, a: &Point3, b: &Point3, c: &Point3) -> f64 {
    // Closest point by the Voronoi regions of Ericson, "Real-Time Collision Detection" §5.1.5.
    let ab = b - a;
    let ac = c - a;
    let ap = q - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (q - a).norm();
    }
    let bp = q - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (q - b).norm();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (q - (a + ab * v)).norm();
    }
    let cp = q - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (q - c).norm();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (q - (a + ac * w)).norm();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (q - (b + (c - b) * w)).norm();
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (q - (a + ab * v + ac * w)).norm()
}

fn segment_segment(p1: &Point3, q1: &Point3, p2: &Point3, q2: &Point3) -> f64 {
    // Dense sampling refined by ternary search on one parameter: independent of any closed form.
    let f = |s: f64| {
        let x = p1 + (q1 - p1) * s;
        let d2 = q2 - p2;
        let t = ((x - p2).dot(&d2) / d2.norm_squared()).clamp(0.0, 1.0);
        (x - (p2 + d2 * t)).norm()
    };
    let mut best = (0..=64)
        .map(|k| (k as f64 / 64.0, f(k as f64 / 64.0)))
        .fold((0.0, f64::MAX), |a, b| if b.1 < a.1 { b } else { a });
    let (mut lo, mut hi) = (
        (best.0 - 1.0 / 64.0).max(0.0),
        (best.0 + 1.0 / 64.0).min(1.0),
    );
    for _ in 0..100 {
        let m1 = lo + (hi - lo) / 3.0;
        let m2 = hi - (hi - lo) / 3.0;
        if f(m1) < f(m2) { hi = m2 } else { lo = m1 }
    }
    best.1 = best.1.min(f(0.5 * (lo + hi)));
    best.1
}

fn segment_hits_triangle(p0: &Point3, p1: &Point3, t: &[Point3; 3]) -> bool {
    let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
    let d0 = (p0 - t[0]).dot(&n);
    let d1 = (p1 - t[0]).dot(&n);
    if d0 * d1 > 0.0 || d0 == d1 {
        return false;
    }
    let x = p0 + (p1 - p0) * (d0 / (d0 - d1));
    (0..3).all(|k| (t[(k + 1) % 3] - t[k]).cross(&(x - t[k])).dot(&n) >= 0.0)
}

fn tri_tri(a: &[Point3; 3], b: &[Point3; 3]) -> f64 {
    for k in 0..3 {
        if segment_hits_triangle(&a[k], &a[(k + 1) % 3], b)
            || segment_hits_triangle(&b[k], &b[(k + 1) % 3], a)
        {
            return 0.0;
        }
    }
    let mut d = f64::MAX;
    for k in 0..3 {
        d = d.min(point_triangle(&a[k], &b[0], &b[1], &b[2]));
        d = d.min(point_triangle(&b[k], &a[0], &a[1], &a[2]));
        for l in 0..3 {
            d = d.min(segment_segment(
                &a[k],
                &a[(k + 1) % 3],
                &b[l],
                &b[(l + 1) % 3],
            ));
        }
    }
    d
}

fn lcg(s: &mut u64) -> f64 {
    *s = s
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*s >> 11) as f64 / (1u64 << 53) as f64
}

// ---------- queries ----------

#[test]
fn point_distances_agree_with_brute_force() {
    let mold = bumpy();
    let q = MoldQuery::new(&mold);
    let mut s = 3u64;
    for _ in 0..300 {
        let x = p(
            lcg(&mut s) * 1.4 - 0.7,
            lcg(&mut s) * 1.2 - 0.6,
            lcg(&mut s) * 0.4 - 0.2,
        );
        let brute = mold
            .triangles()
            .iter()
            .map(|t| {
                point_triangle(
                    &x,
                    &mold.vertices()[t[0]],
                    &mold.vertices()[t[1]],
                    &mold.vertices()[t[2]],
                )
            })
            .fold(f64::MAX, f64::min);
        let c = q.closest(&x);
        assert!(
            (c.distance_m - brute).abs() < 1e-10,
            "{} vs {brute}",
            c.distance_m
        );
        assert!((q.distance(&x) - brute).abs() < 1e-10);
        // The bounded search agrees with the brute-force distance on both sides of its radius.
        for r in [0.01, 0.05, 0.2] {
            if (brute - r).abs() > 1e-9 {
                assert_eq!(
                    q.is_within(&x, r),
                    brute <= r,
                    "within {r} of {x:?} ({brute})"
                );
            }
        }
        // Over the interior of the height field the sign says above or below the surface.
        if x.x.abs() < 0.45 && x.y.abs() < 0.35 && c.distance_m > 1e-3 {
            let surface = 0.05 * (3.0 * x.x).sin() * (2.0 * x.y).cos();
            assert_eq!(c.signed_distance_m > 0.0, x.z > surface, "sign at {x:?}");
        }
    }
}

/// Segment–mold distances (the arm links' clearance) against brute force over every triangle
/// (the segment's ends against the triangle, the segment against its edges, 0 where it passes
/// through), on the bumpy mold and on a fine one (24,000 triangles, where the search goes piece
/// by piece), for short and long segments above, across and below the surface.
#[test]
fn segment_distances_agree_with_brute_force() {
    let fine = height_field(
        |x, y| 0.03 * (7.0 * x).sin() + 0.02 * (5.0 * y).cos(),
        (-0.6, 0.6),
        (-0.5, 0.5),
        120,
        100,
    );
    let mut s = 17u64;
    let mut crossing = 0;
    for mold in [bumpy(), fine] {
        let q = MoldQuery::new(&mold);
        let v = mold.vertices();
        for _ in 0..60 {
            let a = p(
                lcg(&mut s) * 1.2 - 0.6,
                lcg(&mut s) * 1.0 - 0.5,
                lcg(&mut s) * 0.5 - 0.1,
            );
            let dir = p(lcg(&mut s) - 0.5, lcg(&mut s) - 0.5, lcg(&mut s) - 0.5).normalize();
            let b = a + dir * (0.05 + 0.75 * lcg(&mut s));
            let tris: Vec<[Point3; 3]> = mold
                .triangles()
                .iter()
                .map(|t| [v[t[0]], v[t[1]], v[t[2]]])
                .collect();
            // The ends against every triangle bound it from above; the edge pairs are only
            // worth computing for triangles whose box is nearer the segment's box than that.
            let mut brute = tris
                .iter()
                .map(|t| {
                    if segment_hits_triangle(&a, &b, t) {
                        0.0
                    } else {
                        point_triangle(&a, &t[0], &t[1], &t[2])
                            .min(point_triangle(&b, &t[0], &t[1], &t[2]))
                    }
                })
                .fold(f64::MAX, f64::min);
            let (slo, shi) = (a.inf(&b), a.sup(&b));
            for t in &tris {
                let (lo, hi) = (t[0].inf(&t[1]).inf(&t[2]), t[0].sup(&t[1]).sup(&t[2]));
                let gap = (lo - shi).sup(&(slo - hi)).sup(&Point3::zeros()).norm();
                if gap < brute {
                    for k in 0..3 {
                        brute = brute.min(segment_segment(&a, &b, &t[k], &t[(k + 1) % 3]));
                    }
                }
            }
            crossing += usize::from(brute == 0.0);
            for max in [0.02, 0.1, 1.0] {
                let got = q.segment_distance(&a, &b, max);
                if (brute - max).abs() < 1e-9 {
                    continue;
                }
                if brute <= max {
                    let d = got
                        .unwrap_or_else(|| panic!("{a:?}–{b:?}: none within {max}, brute {brute}"));
                    assert!((d - brute).abs() < 1e-9, "{a:?}–{b:?}: {d} vs {brute}");
                } else {
                    assert_eq!(got, None, "{a:?}–{b:?} beyond {max} (brute {brute})");
                }
            }
        }
    }
    assert!(crossing > 5, "{crossing} segments through the mold");
    // A segment 10 km long 0.3 m above the bumps (at most 0.05 m high, so 0.25–0.3 m away) is
    // answered, and one with a NaN end is nowhere near.
    let q = MoldQuery::new(&bumpy());
    let d = q
        .segment_distance(&p(-5e3, 0.1, 0.3), &p(5e3, 0.1, 0.3), 1.0)
        .unwrap();
    assert!((0.25 - 1e-9..=0.3).contains(&d), "{d}");
    assert_eq!(
        q.segment_distance(&p(f64::NAN, 0.0, 0.0), &p(0.0, 0.0, 0.0), 1.0),
        None
    );
}

#[test]
fn a_point_no_distance_can_be_computed_for_is_infinitely_far_not_a_crash() {
    let q = MoldQuery::new(&bumpy());
    // Far but representable: the exact distance (the bumps are within 0.05 m of z = 0).
    let c = q.closest(&p(0.0, 0.0, 1e6));
    assert!((c.distance_m - 1e6).abs() < 0.1, "{}", c.distance_m);
    for x in [
        p(f64::NAN, 0.0, 0.0),
        p(0.0, 0.0, f64::INFINITY),
        p(0.0, 0.0, 1e300),
    ] {
        let c = q.closest(&x);
        assert_eq!(c.distance_m, f64::INFINITY, "{x:?}");
        assert_eq!(c.signed_distance_m, f64::INFINITY, "{x:?}");
    }
}

#[test]
fn triangle_distances_and_intersections_agree_with_brute_force() {
    let mold = bumpy();
    let q = MoldQuery::new(&mold);
    let verts = mold.vertices();
    let mut s = 5u64;
    let mut hits = 0;
    for _ in 0..150 {
        let c = p(
            lcg(&mut s) * 0.8 - 0.4,
            lcg(&mut s) * 0.6 - 0.3,
            lcg(&mut s) * 0.16 - 0.08,
        );
        let r = || 0.0;
        let _ = r;
        let tri =
            [0, 1, 2].map(|_| c + p(lcg(&mut s) - 0.5, lcg(&mut s) - 0.5, lcg(&mut s) - 0.5) * 0.1);
        let brute = mold
            .triangles()
            .iter()
            .map(|t| tri_tri(&tri, &t.map(|i| verts[i])))
            .fold(f64::MAX, f64::min);
        let got = q
            .triangle_distance(&tri, 1.0)
            .map(|x| x.0)
            .unwrap_or(f64::MAX);
        assert!(
            (got - brute).abs() < 1e-7,
            "distance {got} vs brute {brute}"
        );
        let hit = q.triangle_intersects(&tri).is_some();
        assert_eq!(
            hit,
            brute == 0.0,
            "intersection disagrees (brute distance {brute})"
        );
        hits += hit as usize;
    }
    assert!(
        hits > 10 && hits < 140,
        "test should mix hits and misses: {hits}"
    );
}

/// A flat 0.4 m × 0.3 m sheet of triangles at height z over the mold.
fn sheet_at(z: f64) -> (Vec<Point3>, Vec<[usize; 3]>) {
    let (n, m) = (8, 6);
    let mut v = Vec::new();
    for j in 0..=m {
        for i in 0..=n {
            v.push(p(
                -0.2 + 0.4 * i as f64 / n as f64,
                -0.15 + 0.3 * j as f64 / m as f64,
                z,
            ));
        }
    }
    let mut t = Vec::new();
    for j in 0..m {
        for i in 0..n {
            let a = j * (n + 1) + i;
            t.push([a, a + 1, a + n + 2]);
            t.push([a, a + n + 2, a + n + 1]);
        }
    }
    (v, t)
}

#[test]
fn a_sheet_pushed_into_the_mold_collides_and_one_lifted_above_does_not() {
    let mold = bumpy();
    let q = MoldQuery::new(&mold);
    let (v, t) = sheet_at(0.0);
    let all: Vec<usize> = (0..t.len()).collect();
    let c = q.sheet_contact(&v, &t, &all);
    assert_eq!(c.min_distance_m, 0.0);
    assert!(!c.intersecting.is_empty());
    // Lifted 0.1 m: the mold's top within the sheet's footprint is at most 0.05 m, so the gap is
    // between 0.05 and 0.1 m and nothing intersects.
    let (v, t) = sheet_at(0.1);
    let c = q.sheet_contact(&v, &t, &all);
    assert!(c.intersecting.is_empty());
    let brute = t
        .iter()
        .flat_map(|st| mold.triangles().iter().map(move |mt| (st, mt)))
        .map(|(st, mt)| tri_tri(&st.map(|i| v[i]), &mt.map(|i| mold.vertices()[i])))
        .fold(f64::MAX, f64::min);
    assert!(
        (c.min_distance_m - brute).abs() < 1e-7,
        "{} vs {brute}",
        c.min_distance_m
    );
    assert!(c.min_distance_m > 0.05 && c.min_distance_m < 0.1);
}

/// A sheet that passed through a thin tool surface whole (0.1 m below the bumpy mold, whose
/// lowest point is −0.05 m) crosses it nowhere, yet lies inside the tool: every vertex is behind
/// it and the contact is 0. Below the mold but beyond its rim (the sheet hanging past the tool's
/// edge) is beside it, not behind. A closed solid: inside is behind.
#[test]
fn a_sheet_through_a_thin_mold_lies_behind_it_and_collides() {
    let mold = bumpy();
    let q = MoldQuery::new(&mold);
    let (v, t) = sheet_at(-0.1);
    let all: Vec<usize> = (0..t.len()).collect();
    let c = q.sheet_contact(&v, &t, &all);
    assert!(c.intersecting.is_empty());
    assert_eq!(c.behind.len(), v.len().min(64));
    assert_eq!(c.min_distance_m, 0.0);
    // Above: nothing behind (the bumps reach 0.05 m at most).
    let (v, t) = sheet_at(0.1);
    assert!(q.sheet_contact(&v, &t, &all).behind.is_empty());
    // Point by point: under the middle (closest point inside a face) is behind; under and past
    // the rim at x = 0.5 m (closest point on the rim) is not, however far down.
    assert!(q.closest(&p(0.0, 0.0, -0.2)).behind);
    assert!(!q.closest(&p(0.0, 0.0, 0.2)).behind);
    assert!(!q.closest(&p(0.8, 0.0, -0.2)).behind);
    assert!(!q.closest(&p(0.6, 0.1, -1.0)).behind);
    // A closed unit cube (wound at random: the mold orients it outward): inside is behind.
    let corners: Vec<Point3> = (0..8)
        .map(|k| p((k & 1) as f64, ((k >> 1) & 1) as f64, ((k >> 2) & 1) as f64))
        .collect();
    let quads = [
        [0, 1, 3, 2],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 3, 7, 5],
    ];
    let tris: Vec<[usize; 3]> = quads
        .iter()
        .enumerate()
        .flat_map(|(k, &[a, b, c, d])| {
            if k % 2 == 0 {
                [[a, b, c], [a, c, d]]
            } else {
                [[a, c, b], [a, d, c]]
            }
        })
        .collect();
    let cube = Mold::new(corners, tris, &MoldLimits::default()).unwrap();
    let q = MoldQuery::new(&cube);
    assert!(q.closest(&p(0.5, 0.5, 0.4)).behind);
    assert!(q.closest(&p(0.5, 0.5, 0.4)).signed_distance_m < 0.0);
    assert!(!q.closest(&p(0.5, 0.5, 1.4)).behind);
    assert!(!q.closest(&p(1.5, 0.5, -0.4)).behind);
    assert!(!q.closest(&p(0.5, -0.3, 0.5)).behind);
}

#[test]
fn self_contact_finds_a_folded_sheet_and_agrees_with_brute_force() {
    // A strip folded over itself at a gap of 2 mm.
    let (mut v, t) = sheet_at(0.0);
    for x in &mut v {
        if x.x > 0.0 {
            *x = p(-x.x, x.y, 0.002);
        }
    }
    let c = self_contact(&v, &t, 0.01);
    let mut brute = f64::MAX;
    for a in 0..t.len() {
        for b in a + 1..t.len() {
            if t[a].iter().any(|i| t[b].contains(i)) {
                continue;
            }
            brute = brute.min(tri_tri(&t[a].map(|i| v[i]), &t[b].map(|i| v[i])));
        }
    }
    assert!(brute < 0.01);
    assert!(
        (c.min_distance_m - brute).abs() < 1e-9,
        "{} vs {brute}",
        c.min_distance_m
    );
    // Flat and unfolded: nothing within 1 cm but adjacent triangles.
    let (v, t) = sheet_at(0.0);
    let c = self_contact(&v, &t, 0.01);
    assert!(c.pair.is_none() && c.min_distance_m == 0.01);
}

// ---------- import ----------

fn cube_obj() -> String {
    "# unit square pyramid\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\nf 1 2 3 4\nf 1/1 2/2 5/5\nf 2 3 5\nf -3 -2 -1\nf 4 1 5\n".into()
}

#[test]
fn obj_ply_and_stl_read_the_same_mold() {
    let lim = MoldLimits::default();
    let obj = read_mold(
        cube_obj().as_bytes(),
        MeshFormat::Obj,
        LengthUnit::Metre,
        &lim,
    )
    .unwrap();
    assert_eq!(obj.triangles().len(), 6);
    assert_eq!(obj.vertices().len(), 5);
    // Area: base 1 + four faces of base 1 and slant height sqrt(0.5² + 1²).
    let area = 1.0 + 4.0 * 0.5 * (0.25f64 + 1.0).sqrt();
    assert!((obj.area_m2() - area).abs() < 1e-12);
    // Binary STL round trip (float32) with welding back to 5 vertices.
    let stl = to_stl_binary(&obj, "pyramid");
    let back = read_mold(&stl, MeshFormat::Stl, LengthUnit::Metre, &lim).unwrap();
    assert_eq!(back.vertices().len(), 5);
    assert!((back.area_m2() - area).abs() < 1e-6);
    // ASCII STL in millimetres.
    let mut ascii = String::from("solid p\n");
    for t in obj.triangles() {
        ascii += "facet normal 0 0 0\nouter loop\n";
        for &i in t {
            let v = obj.vertices()[i] * 1000.0;
            ascii += &format!("vertex {} {} {}\n", v.x, v.y, v.z);
        }
        ascii += "endloop\nendfacet\n";
    }
    ascii += "endsolid p\n";
    let mm = read_mold(
        ascii.as_bytes(),
        MeshFormat::Stl,
        LengthUnit::Millimetre,
        &lim,
    )
    .unwrap();
    assert!((mm.area_m2() - area).abs() < 1e-12);
    // PLY ASCII and binary little endian.
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        6
    );
    for v in obj.vertices() {
        ply += &format!("{} {} {}\n", v.x, v.y, v.z);
    }
    for t in obj.triangles() {
        ply += &format!("3 {} {} {}\n", t[0], t[1], t[2]);
    }
    let a = read_mold(ply.as_bytes(), MeshFormat::Ply, LengthUnit::Metre, &lim).unwrap();
    assert!((a.area_m2() - area).abs() < 1e-12);
    let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty double x\nproperty double y\nproperty double z\nproperty uchar red\nelement face 6\nproperty list uchar uint vertex_indices\nend_header\n".to_vec();
    for v in obj.vertices() {
        for c in v.iter() {
            bin.extend_from_slice(&c.to_le_bytes());
        }
        bin.push(255);
    }
    for t in obj.triangles() {
        bin.push(3);
        for &i in t {
            bin.extend_from_slice(&(i as u32).to_le_bytes());
        }
    }
    let b = read_mold(&bin, MeshFormat::Ply, LengthUnit::Metre, &lim).unwrap();
    assert!((b.area_m2() - area).abs() < 1e-12);
}

#[test]
fn bad_meshes_are_rejected_naming_the_problem() {
    let lim = MoldLimits::default();
    let v = vec![
        p(0.0, 0.0, 0.0),
        p(1.0, 0.0, 0.0),
        p(0.0, 1.0, 0.0),
        p(2.0, 0.0, 0.0),
    ];
    let err = |v: Vec<Point3>, t: Vec<[usize; 3]>| Mold::new(v, t, &lim).unwrap_err();
    assert_eq!(err(v.clone(), vec![]), MoldError::Empty);
    assert_eq!(
        err(v.clone(), vec![[0, 1, 2], [0, 1, 7]]),
        MoldError::IndexOutOfRange {
            index: 1,
            vertex: 7,
            count: 4
        }
    );
    assert_eq!(
        err(v.clone(), vec![[0, 1, 2], [0, 1, 3]]),
        MoldError::Degenerate { index: 1 }
    );
    assert_eq!(
        err(v.clone(), vec![[0, 1, 1]]),
        MoldError::Degenerate { index: 0 }
    );
    assert_eq!(
        err(v.clone(), vec![[0, 1, 2], [1, 2, 0]]),
        MoldError::Duplicate { index: 1, first: 0 }
    );
    let mut nan = v.clone();
    nan[2].y = f64::NAN;
    assert_eq!(
        err(nan, vec![[0, 1, 2]]),
        MoldError::NonFiniteVertex { index: 2 }
    );
    // A mold in millimetres read as metres is absurdly large.
    let big: Vec<Point3> = v.iter().map(|x| x * 1000.0).collect();
    assert!(matches!(
        err(big, vec![[0, 1, 2]]),
        MoldError::AbsurdSize { .. }
    ));
    // A vertex so far out that the bounding box's diagonal overflows still reports a size (the
    // largest span), in a form a person can read.
    let mut far = v.clone();
    far[2].x = 1e300;
    let e = err(far, vec![[0, 1, 2]]);
    match &e {
        MoldError::AbsurdSize { extent_m, .. } => {
            assert!(extent_m.is_finite() && *extent_m >= 1e300)
        }
        other => panic!("expected AbsurdSize, got {other:?}"),
    }
    assert!(e.to_string().starts_with("mold size 1.000e300 m"), "{e}");
    let few = MoldLimits {
        max_triangles: 1,
        ..MoldLimits::default()
    };
    assert!(matches!(
        Mold::new(v, vec![[0, 1, 2], [1, 3, 2]], &few),
        Err(MoldError::TooManyTriangles { count: 2, limit: 1 })
    ));
    // File syntax errors.
    let e = read_mold(
        b"v 0 0 0\nf 1 2 3\n",
        MeshFormat::Obj,
        LengthUnit::Metre,
        &lim,
    )
    .unwrap_err();
    assert!(e.to_string().contains("line 2"), "{e}");
    let e = read_mold(b"garbage", MeshFormat::Stl, LengthUnit::Metre, &lim).unwrap_err();
    assert!(matches!(e, MeshFileError::Syntax { .. }));
    let e = read_mold(
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
        MeshFormat::Ply,
        LengthUnit::Metre,
        &lim,
    )
    .unwrap_err();
    assert!(e.to_string().contains("x, y or z"), "{e}");
}
