//! Point-cloud files for offline analysis: PLY (ASCII or binary, through the mesh reader) and
//! PCD (the Point Cloud Library's format, `DATA ascii` or `binary`; fields x, y, z of type F
//! size 4 or 8 among any others). Points in metres.

use crate::geometry::{Point3, read_ply_points};

/// Why a cloud file was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{format}: {reason}")]
pub struct CloudFileError {
    pub format: &'static str,
    pub reason: String,
}

fn err(format: &'static str, reason: impl Into<String>) -> CloudFileError {
    CloudFileError {
        format,
        reason: reason.into(),
    }
}

/// Reads a PLY point cloud.
pub fn read_ply_cloud(bytes: &[u8], max_points: usize) -> Result<Vec<Point3>, CloudFileError> {
    read_ply_points(bytes, max_points).map_err(|e| match e {
        // The mesh reader's syntax errors already say which format they are about.
        crate::geometry::MeshFileError::Syntax { format, reason } => err(format, reason),
        other => err("PLY", other.to_string()),
    })
}

/// Reads a PCD point cloud.
pub fn read_pcd(bytes: &[u8], max_points: usize) -> Result<Vec<Point3>, CloudFileError> {
    // The header is text up to and including the DATA line.
    let mut pos = 0;
    let mut fields: Vec<String> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<char> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let mut points: Option<usize> = None;
    let mut data = None;
    while pos < bytes.len() {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |i| pos + i);
        let line = std::str::from_utf8(&bytes[pos..end])
            .map_err(|_| err("PCD", "header is not text"))?
            .trim();
        pos = end + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut w = line.split_whitespace();
        let key = w.next().unwrap_or("").to_ascii_uppercase();
        let rest: Vec<&str> = w.collect();
        let nums = |what: &str| -> Result<Vec<usize>, CloudFileError> {
            rest.iter()
                .map(|t| {
                    t.parse()
                        .map_err(|_| err("PCD", format!("{what}: bad number `{t}`")))
                })
                .collect()
        };
        match key.as_str() {
            "FIELDS" => fields = rest.iter().map(|s| s.to_string()).collect(),
            "SIZE" => sizes = nums("SIZE")?,
            "TYPE" => {
                types = rest
                    .iter()
                    .map(|s| s.chars().next().unwrap_or('?'))
                    .collect()
            }
            "COUNT" => counts = nums("COUNT")?,
            "POINTS" => points = nums("POINTS")?.first().copied(),
            "DATA" => {
                data = Some(rest.first().copied().unwrap_or("").to_ascii_lowercase());
                break;
            }
            _ => {}
        }
    }
    let data = data.ok_or_else(|| err("PCD", "no DATA line"))?;
    let n = points.ok_or_else(|| err("PCD", "no POINTS line"))?;
    if n > max_points {
        return Err(err("PCD", format!("{n} points, at most {max_points}")));
    }
    if counts.is_empty() {
        counts = vec![1; fields.len()];
    }
    if sizes.len() != fields.len() || types.len() != fields.len() || counts.len() != fields.len() {
        return Err(err("PCD", "FIELDS, SIZE, TYPE and COUNT differ in length"));
    }
    let idx = |name: &str| {
        fields
            .iter()
            .position(|f| f == name)
            .ok_or_else(|| err("PCD", format!("no `{name}` field")))
    };
    let (ix, iy, iz) = (idx("x")?, idx("y")?, idx("z")?);
    for &i in &[ix, iy, iz] {
        if types[i] != 'F' || !(sizes[i] == 4 || sizes[i] == 8) || counts[i] != 1 {
            return Err(err(
                "PCD",
                format!("field `{}` must be F 4 or F 8, count 1", fields[i]),
            ));
        }
    }
    let mut out = Vec::with_capacity(n);
    match data.as_str() {
        "ascii" => {
            let text = std::str::from_utf8(&bytes[pos.min(bytes.len())..])
                .map_err(|_| err("PCD", "body is not text"))?;
            let width: usize = counts.iter().sum();
            // Column of each field's first value.
            let col = |i: usize| counts[..i].iter().sum::<usize>();
            for (k, line) in text
                .lines()
                .filter(|l| !l.trim().is_empty())
                .take(n)
                .enumerate()
            {
                let v: Vec<&str> = line.split_whitespace().collect();
                if v.len() < width {
                    return Err(err(
                        "PCD",
                        format!("point {k}: {} values, {width} expected", v.len()),
                    ));
                }
                let f = |i: usize| -> Result<f64, CloudFileError> {
                    let t = v[col(i)];
                    if t.eq_ignore_ascii_case("nan") {
                        return Ok(f64::NAN);
                    }
                    t.parse()
                        .map_err(|_| err("PCD", format!("point {k}: bad number `{t}`")))
                };
                out.push(Point3::new(f(ix)?, f(iy)?, f(iz)?));
            }
        }
        "binary" => {
            let stride: usize = sizes.iter().zip(&counts).map(|(s, c)| s * c).sum();
            let off = |i: usize| -> usize { (0..i).map(|j| sizes[j] * counts[j]).sum() };
            let body = &bytes[pos.min(bytes.len())..];
            if body.len() < n * stride {
                return Err(err(
                    "PCD",
                    format!(
                        "binary body holds {} of {n} points",
                        body.len() / stride.max(1)
                    ),
                ));
            }
            let read = |rec: &[u8], i: usize| -> f64 {
                let o = off(i);
                if sizes[i] == 4 {
                    f32::from_le_bytes(rec[o..o + 4].try_into().expect("4 bytes")) as f64
                } else {
                    f64::from_le_bytes(rec[o..o + 8].try_into().expect("8 bytes"))
                }
            };
            for rec in body.chunks_exact(stride).take(n) {
                out.push(Point3::new(read(rec, ix), read(rec, iy), read(rec, iz)));
            }
        }
        other => {
            return Err(err(
                "PCD",
                format!("DATA {other} is not supported (ascii or binary)"),
            ));
        }
    }
    if out.len() < n {
        return Err(err(
            "PCD",
            format!("the body holds {} of {n} points", out.len()),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ply_syntax_error_names_its_format_once() {
        let e = read_ply_cloud(b"ply\nformat ascii 1.0\n", 10).unwrap_err();
        assert_eq!(e.format, "PLY");
        assert_eq!(e.to_string(), "PLY: no `end_header` line");
    }

    #[test]
    fn pcd_ascii_and_binary() {
        let ascii = b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n0.1 0.2 0.3 0\n-1 2.5 nan 0\n";
        let p = read_pcd(ascii, 10).unwrap();
        assert_eq!(p.len(), 2);
        assert!((p[0] - Point3::new(0.1, 0.2, 0.3)).norm() < 1e-12);
        assert!(p[1].z.is_nan());
        let mut bin =
            b"FIELDS intensity x y z\nSIZE 2 4 4 8\nTYPE U F F F\nPOINTS 1\nDATA binary\n".to_vec();
        bin.extend(7u16.to_le_bytes());
        bin.extend(1.5f32.to_le_bytes());
        bin.extend((-2.0f32).to_le_bytes());
        bin.extend(0.25f64.to_le_bytes());
        let p = read_pcd(&bin, 10).unwrap();
        assert_eq!(p, vec![Point3::new(1.5, -2.0, 0.25)]);
        assert!(read_pcd(ascii, 1).is_err());
        assert!(
            read_pcd(
                b"FIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA ascii\n",
                10
            )
            .is_err()
        );
        assert!(
            read_pcd(
                b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n",
                10
            )
            .is_err()
        );
    }

    #[test]
    fn ply_cloud() {
        let ply = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 1\n1 2 3\n";
        let p = read_ply_cloud(ply, 10).unwrap();
        assert_eq!(p[1], Point3::new(1.0, 2.0, 3.0));
        assert!(read_ply_cloud(ply, 1).is_err());
    }
}
