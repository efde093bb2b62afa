//! Mold mesh file formats: STL (binary and ASCII), Wavefront OBJ and PLY (ASCII and binary), read
//! from bytes (the caller does the I/O), scaled by a length unit, then validated as a [`Mold`].
//! Also a binary STL writer for the generated example molds.

use super::Point3;
use super::mold::{Mold, MoldError, MoldLimits};

/// A mesh file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    Stl,
    Obj,
    Ply,
}

impl MeshFormat {
    /// The format named by a file extension (case-insensitive), if known.
    pub fn from_extension(ext: &str) -> Option<Self> {
        match ext.to_ascii_lowercase().as_str() {
            "stl" => Some(Self::Stl),
            "obj" => Some(Self::Obj),
            "ply" => Some(Self::Ply),
            _ => None,
        }
    }

    /// The format named by `stl`, `obj` or `ply`.
    pub fn parse(name: &str) -> Option<Self> {
        Self::from_extension(name)
    }
}

/// The length unit of a file's coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LengthUnit {
    #[default]
    Metre,
    Centimetre,
    Millimetre,
    Inch,
}

impl LengthUnit {
    /// `m`, `cm`, `mm` or `in`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "m" => Some(Self::Metre),
            "cm" => Some(Self::Centimetre),
            "mm" => Some(Self::Millimetre),
            "in" | "inch" => Some(Self::Inch),
            _ => None,
        }
    }

    /// Metres per unit.
    pub fn metres(self) -> f64 {
        match self {
            Self::Metre => 1.0,
            Self::Centimetre => 0.01,
            Self::Millimetre => 0.001,
            Self::Inch => 0.0254,
        }
    }
}

/// A mesh file that cannot be read, or whose mesh is not an acceptable mold.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshFileError {
    #[error("{format}: {reason}")]
    Syntax {
        format: &'static str,
        reason: String,
    },
    #[error(transparent)]
    Mold(#[from] MoldError),
}

fn syntax(format: &'static str, reason: impl Into<String>) -> MeshFileError {
    MeshFileError::Syntax {
        format,
        reason: reason.into(),
    }
}

/// Raw vertices and triangles as a file holds them.
type Soup = (Vec<Point3>, Vec<[usize; 3]>);

/// Reads a mold from file bytes.
pub fn read_mold(
    bytes: &[u8],
    format: MeshFormat,
    unit: LengthUnit,
    limits: &MoldLimits,
) -> Result<Mold, MeshFileError> {
    let (mut vertices, triangles) = match format {
        MeshFormat::Stl => read_stl(bytes, limits.max_triangles)?,
        MeshFormat::Obj => read_obj(bytes, limits.max_triangles)?,
        MeshFormat::Ply => read_ply(bytes, limits.max_triangles)?,
    };
    let s = unit.metres();
    for v in &mut vertices {
        *v *= s;
    }
    Ok(Mold::new(vertices, triangles, limits)?)
}

fn too_many(count: usize, limit: usize) -> MeshFileError {
    MeshFileError::Mold(MoldError::TooManyTriangles { count, limit })
}

// ---------- STL ----------

fn read_stl(bytes: &[u8], max_triangles: usize) -> Result<Soup, MeshFileError> {
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if bytes.len() == 84 + 50 * n {
            return read_stl_binary(bytes, n, max_triangles);
        }
    }
    let head = &bytes[..bytes.len().min(5)];
    if head.eq_ignore_ascii_case(b"solid") {
        return read_stl_ascii(bytes, max_triangles);
    }
    Err(syntax(
        "STL",
        format!(
            "neither binary (size {} is not 84 + 50·count) nor ASCII (does not start with `solid`)",
            bytes.len()
        ),
    ))
}

fn read_stl_binary(bytes: &[u8], n: usize, max_triangles: usize) -> Result<Soup, MeshFileError> {
    if n > max_triangles {
        return Err(too_many(n, max_triangles));
    }
    let f =
        |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]) as f64;
    let mut vertices = Vec::with_capacity(3 * n);
    let mut triangles = Vec::with_capacity(n);
    for t in 0..n {
        let base = 84 + 50 * t + 12;
        for k in 0..3 {
            let o = base + 12 * k;
            vertices.push(Point3::new(f(o), f(o + 4), f(o + 8)));
        }
        triangles.push([3 * t, 3 * t + 1, 3 * t + 2]);
    }
    Ok((vertices, triangles))
}

fn read_stl_ascii(bytes: &[u8], max_triangles: usize) -> Result<Soup, MeshFileError> {
    let text =
        std::str::from_utf8(bytes).map_err(|_| syntax("STL (ASCII)", "not valid UTF-8 text"))?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let mut pending = 0usize;
    for (no, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("vertex") => {
                let p = parse3(&mut it).ok_or_else(|| {
                    syntax(
                        "STL (ASCII)",
                        format!("line {}: `vertex` needs three numbers", no + 1),
                    )
                })?;
                vertices.push(p);
                pending += 1;
            }
            Some("endloop") => {
                if pending != 3 {
                    return Err(syntax(
                        "STL (ASCII)",
                        format!("line {}: a facet has {pending} vertices, not 3", no + 1),
                    ));
                }
                let b = vertices.len() - 3;
                triangles.push([b, b + 1, b + 2]);
                if triangles.len() > max_triangles {
                    return Err(too_many(triangles.len(), max_triangles));
                }
                pending = 0;
            }
            _ => {}
        }
    }
    if pending != 0 {
        return Err(syntax("STL (ASCII)", "file ends inside a facet"));
    }
    Ok((vertices, triangles))
}

fn parse3<'a>(it: &mut impl Iterator<Item = &'a str>) -> Option<Point3> {
    let x = it.next()?.parse().ok()?;
    let y = it.next()?.parse().ok()?;
    let z = it.next()?.parse().ok()?;
    Some(Point3::new(x, y, z))
}

/// Binary STL bytes of a mold (float32 coordinates, facet normals from the vertex order).
pub fn to_stl_binary(mold: &Mold, header: &str) -> Vec<u8> {
    let tris = mold.triangles();
    let mut out = Vec::with_capacity(84 + 50 * tris.len());
    let mut h = [b' '; 80];
    for (d, s) in h.iter_mut().zip(header.bytes()) {
        *d = s;
    }
    // A binary STL header must not begin with "solid" or readers take it for ASCII.
    if h.starts_with(b"solid") {
        h[0] = b'S';
    }
    out.extend_from_slice(&h);
    out.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    let v = mold.vertices();
    for t in tris {
        let [a, b, c] = t.map(|i| v[i]);
        let n = (b - a).cross(&(c - a)).normalize();
        for p in [n, a, b, c] {
            for k in 0..3 {
                out.extend_from_slice(&(p[k] as f32).to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    out
}

// ---------- OBJ ----------

fn read_obj(bytes: &[u8], max_triangles: usize) -> Result<Soup, MeshFileError> {
    let text = std::str::from_utf8(bytes).map_err(|_| syntax("OBJ", "not valid UTF-8 text"))?;
    let mut vertices: Vec<Point3> = Vec::new();
    let mut triangles = Vec::new();
    for (no, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let p = parse3(&mut it).ok_or_else(|| {
                    syntax("OBJ", format!("line {}: `v` needs three numbers", no + 1))
                })?;
                vertices.push(p);
            }
            Some("f") => {
                let mut idx = Vec::with_capacity(4);
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| {
                        syntax("OBJ", format!("line {}: bad face index `{tok}`", no + 1))
                    })?;
                    // 1-based; negative counts back from the latest vertex.
                    let k = if i > 0 {
                        i - 1
                    } else if i < 0 {
                        vertices.len() as i64 + i
                    } else {
                        -1
                    };
                    if k < 0 || k as usize >= vertices.len() {
                        return Err(syntax(
                            "OBJ",
                            format!(
                                "line {}: face index {i} refers to no vertex defined so far",
                                no + 1
                            ),
                        ));
                    }
                    idx.push(k as usize);
                }
                if idx.len() < 3 {
                    return Err(syntax(
                        "OBJ",
                        format!("line {}: a face needs at least 3 vertices", no + 1),
                    ));
                }
                for k in 1..idx.len() - 1 {
                    triangles.push([idx[0], idx[k], idx[k + 1]]);
                }
                if triangles.len() > max_triangles {
                    return Err(too_many(triangles.len(), max_triangles));
                }
            }
            _ => {}
        }
    }
    Ok((vertices, triangles))
}

// ---------- PLY ----------

#[derive(Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

#[derive(Clone, Copy)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
}

struct Property {
    name: String,
    /// `Some(count type)` for a list property.
    list: Option<Scalar>,
    ty: Scalar,
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

/// Reads values from the body of a PLY file in either encoding.
struct PlyReader<'a> {
    enc: Encoding,
    bytes: &'a [u8],
    pos: usize,
    tokens: std::str::SplitAsciiWhitespace<'a>,
}

impl PlyReader<'_> {
    fn value(&mut self, ty: Scalar) -> Result<f64, MeshFileError> {
        if self.enc == Encoding::Ascii {
            let tok = self
                .tokens
                .next()
                .ok_or_else(|| syntax("PLY", "file ends before all elements are read"))?;
            return tok
                .parse()
                .map_err(|_| syntax("PLY", format!("bad number `{tok}`")));
        }
        let n = ty.size();
        if self.pos + n > self.bytes.len() {
            return Err(syntax("PLY", "file ends before all elements are read"));
        }
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(&self.bytes[self.pos..self.pos + n]);
        if self.enc == Encoding::Big {
            b[..n].reverse();
        }
        self.pos += n;
        Ok(match ty {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(b),
        })
    }
}

fn read_ply(bytes: &[u8], max_triangles: usize) -> Result<Soup, MeshFileError> {
    let end = find(bytes, b"end_header").ok_or_else(|| syntax("PLY", "no `end_header` line"))?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| syntax("PLY", "header is not text"))?;
    let mut body = end + "end_header".len();
    // The body starts after the end of the header line (LF or CRLF).
    while body < bytes.len() && bytes[body] != b'\n' {
        body += 1;
    }
    body += 1;
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(syntax("PLY", "file does not start with `ply`"));
    }
    let mut enc = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", f, _] => {
                enc = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::Little,
                    "binary_big_endian" => Encoding::Big,
                    other => return Err(syntax("PLY", format!("unknown format `{other}`"))),
                })
            }
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| syntax("PLY", format!("bad element count `{count}`")))?,
                props: Vec::new(),
            }),
            ["property", "list", ct, ty, name] => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| syntax("PLY", "property before any element"))?;
                e.props.push(Property {
                    name: name.to_string(),
                    list: Some(
                        Scalar::parse(ct)
                            .ok_or_else(|| syntax("PLY", format!("unknown type `{ct}`")))?,
                    ),
                    ty: Scalar::parse(ty)
                        .ok_or_else(|| syntax("PLY", format!("unknown type `{ty}`")))?,
                });
            }
            ["property", ty, name] => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| syntax("PLY", "property before any element"))?;
                e.props.push(Property {
                    name: name.to_string(),
                    list: None,
                    ty: Scalar::parse(ty)
                        .ok_or_else(|| syntax("PLY", format!("unknown type `{ty}`")))?,
                });
            }
            _ => {}
        }
    }
    let enc = enc.ok_or_else(|| syntax("PLY", "no `format` line"))?;
    let text_body = if enc == Encoding::Ascii {
        std::str::from_utf8(&bytes[body.min(bytes.len())..])
            .map_err(|_| syntax("PLY", "ASCII body is not text"))?
    } else {
        ""
    };
    let mut r = PlyReader {
        enc,
        bytes,
        pos: body,
        tokens: text_body.split_ascii_whitespace(),
    };
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        if is_face && e.count > max_triangles {
            return Err(too_many(e.count, max_triangles));
        }
        let xyz: Vec<Option<usize>> = ["x", "y", "z"]
            .iter()
            .map(|n| {
                e.props
                    .iter()
                    .position(|p| p.name == *n && p.list.is_none())
            })
            .collect();
        if is_vertex && xyz.iter().any(Option::is_none) {
            return Err(syntax("PLY", "vertex element lacks x, y or z"));
        }
        for _ in 0..e.count {
            let mut p = Point3::zeros();
            for (k, prop) in e.props.iter().enumerate() {
                match prop.list {
                    None => {
                        let v = r.value(prop.ty)?;
                        if is_vertex {
                            if let Some(c) = xyz.iter().position(|&i| i == Some(k)) {
                                p[c] = v;
                            }
                        }
                    }
                    Some(ct) => {
                        let n = r.value(ct)?;
                        if !(0.0..=1e6).contains(&n) {
                            return Err(syntax("PLY", format!("bad list length {n}")));
                        }
                        let mut idx = Vec::with_capacity(n as usize);
                        for _ in 0..n as usize {
                            idx.push(r.value(prop.ty)?);
                        }
                        let face_prop =
                            prop.name == "vertex_indices" || prop.name == "vertex_index";
                        if is_face && face_prop {
                            if idx.len() < 3 {
                                return Err(syntax("PLY", "a face has fewer than 3 vertices"));
                            }
                            if idx.iter().any(|&v| v < 0.0) {
                                return Err(syntax("PLY", "negative face index"));
                            }
                            let idx: Vec<usize> = idx.iter().map(|&v| v as usize).collect();
                            for k in 1..idx.len() - 1 {
                                triangles.push([idx[0], idx[k], idx[k + 1]]);
                            }
                            if triangles.len() > max_triangles {
                                return Err(too_many(triangles.len(), max_triangles));
                            }
                        }
                    }
                }
            }
            if is_vertex {
                vertices.push(p);
            }
        }
    }
    Ok((vertices, triangles))
}

/// The vertices of a PLY file (any encoding), e.g. a point cloud; faces, if any, are read and
/// dropped. At most `max_points` vertices.
pub fn read_ply_points(bytes: &[u8], max_points: usize) -> Result<Vec<Point3>, MeshFileError> {
    let (v, _) = read_ply(bytes, usize::MAX)?;
    if v.len() > max_points {
        return Err(syntax(
            "PLY",
            format!("{} points, at most {max_points}", v.len()),
        ));
    }
    Ok(v)
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}
