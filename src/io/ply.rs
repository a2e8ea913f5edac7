//! PLY meshes and point clouds.
//!
//! Writing ([`write_mesh_ply`], [`write_points_ply`]): `element vertex` with `float x y z`,
//! then `float nx ny nz` when the mesh has normals, then `uchar red green blue` when it has
//! colours; `element face` with `list uchar int vertex_indices` (triangles). Binary
//! little-endian by default (what Open3D, MeshLab and Blender read fastest), ASCII on request.
//! Every write goes through [`write_atomic`].
//!
//! Reading ([`read_ply`], [`parse_ply`]) is tolerant of what other tools write: `ascii`,
//! `binary_little_endian` and `binary_big_endian`; any scalar type (`char`..`double`, also
//! spelt `int8`..`float64`) for any property; colours as `uchar` (kept), `ushort` (/ 257)
//! or floats in [0, 1] (x 255); normals only when all three of `nx ny nz` are there; faces
//! from a `vertex_indices` (or `vertex_index`) list of any count and index type, polygons
//! fan-triangulated (`a b c d` -> `a b c`, `a c d`); every other property and element
//! (alpha, texture coordinates, edges, materials, comments, `obj_info`) skipped. A file
//! without faces reads as a point cloud (no triangles).

use super::write_atomic;
use crate::error::{Error, Result};
use crate::io::Mesh;
use std::io::Write;
use std::path::Path;

/// PLY encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyFormat {
    BinaryLittleEndian,
    Ascii,
}

impl PlyFormat {
    fn header_name(self) -> &'static str {
        match self {
            PlyFormat::BinaryLittleEndian => "binary_little_endian",
            PlyFormat::Ascii => "ascii",
        }
    }
}

// ---------------------------------------------------------------------------------- write

/// Checks the per-vertex arrays agree and every value is usable.
fn check_vertices(positions: &[[f32; 3]], normals: &[[f32; 3]], colors: &[[u8; 3]]) -> Result<()> {
    let n = positions.len();
    if !normals.is_empty() && normals.len() != n {
        return Err(Error::InvalidArgument(format!("{} normals for {n} vertices (need one per vertex or none)", normals.len())));
    }
    if !colors.is_empty() && colors.len() != n {
        return Err(Error::InvalidArgument(format!("{} colours for {n} vertices (need one per vertex or none)", colors.len())));
    }
    if let Some(i) = positions.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::InvalidArgument(format!("vertex {i} is not finite ({:?})", positions[i])));
    }
    if let Some(i) = normals.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::InvalidArgument(format!("normal {i} is not finite ({:?})", normals[i])));
    }
    Ok(())
}

fn vertex_header(h: &mut String, n: usize, normals: bool, colors: bool) {
    h.push_str(&format!("element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"));
    if normals {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if colors {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
}

fn write_vertices<W: Write>(
    w: &mut W,
    format: PlyFormat,
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    colors: &[[u8; 3]],
) -> std::io::Result<()> {
    for (i, p) in positions.iter().enumerate() {
        match format {
            PlyFormat::BinaryLittleEndian => {
                // one small buffer per vertex: 12 + 12 + 3 bytes at most
                let mut b = [0u8; 27];
                let mut o = 0;
                for v in p.iter().chain(normals.get(i).into_iter().flatten()) {
                    b[o..o + 4].copy_from_slice(&v.to_le_bytes());
                    o += 4;
                }
                if let Some(c) = colors.get(i) {
                    b[o..o + 3].copy_from_slice(c);
                    o += 3;
                }
                w.write_all(&b[..o])?;
            }
            PlyFormat::Ascii => {
                write!(w, "{} {} {}", p[0], p[1], p[2])?;
                if let Some(n) = normals.get(i) {
                    write!(w, " {} {} {}", n[0], n[1], n[2])?;
                }
                if let Some(c) = colors.get(i) {
                    write!(w, " {} {} {}", c[0], c[1], c[2])?;
                }
                writeln!(w)?;
            }
        }
    }
    Ok(())
}

/// Writes a triangle mesh (see the module doc for the layout). Fails, writing nothing, when
/// the normals or colours are not one per vertex (or empty), a position or normal is not
/// finite, or a triangle names a vertex that does not exist.
pub fn write_mesh_ply(path: impl AsRef<Path>, mesh: &Mesh, format: PlyFormat) -> Result<()> {
    check_vertices(&mesh.positions, &mesh.normals, &mesh.colors)?;
    let n = mesh.positions.len();
    if let Some(i) = mesh.triangles.iter().position(|t| t.iter().any(|&v| v as usize >= n)) {
        return Err(Error::InvalidArgument(format!("triangle {i} {:?} names a vertex past the {n} vertices", mesh.triangles[i])));
    }
    let mut h = format!("ply\nformat {} 1.0\ncomment drnet-wgpu mesh, metres\n", format.header_name());
    vertex_header(&mut h, n, !mesh.normals.is_empty(), !mesh.colors.is_empty());
    h.push_str(&format!("element face {}\nproperty list uchar int vertex_indices\nend_header\n", mesh.triangles.len()));
    write_atomic(path.as_ref(), |w| {
        w.write_all(h.as_bytes())?;
        write_vertices(w, format, &mesh.positions, &mesh.normals, &mesh.colors)?;
        for t in &mesh.triangles {
            match format {
                PlyFormat::BinaryLittleEndian => {
                    let mut b = [3u8; 13];
                    for (k, v) in t.iter().enumerate() {
                        b[1 + 4 * k..5 + 4 * k].copy_from_slice(&(*v as i32).to_le_bytes());
                    }
                    w.write_all(&b)?;
                }
                PlyFormat::Ascii => writeln!(w, "3 {} {} {}", t[0], t[1], t[2])?,
            }
        }
        Ok(())
    })
}

/// Writes a point cloud: `positions` with optional per-point `normals` and `colors` (empty
/// slices for none), and a `comment` line for the header (say the frame and units).
pub fn write_points_ply(
    path: impl AsRef<Path>,
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    colors: &[[u8; 3]],
    format: PlyFormat,
    comment: &str,
) -> Result<()> {
    check_vertices(positions, normals, colors)?;
    let mut h = format!("ply\nformat {} 1.0\n", format.header_name());
    for line in comment.lines() {
        h.push_str(&format!("comment {line}\n"));
    }
    vertex_header(&mut h, positions.len(), !normals.is_empty(), !colors.is_empty());
    h.push_str("end_header\n");
    write_atomic(path.as_ref(), |w| {
        w.write_all(h.as_bytes())?;
        write_vertices(w, format, positions, normals, colors)
    })
}

// ----------------------------------------------------------------------------------- read

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar { name: String, ty: Scalar },
    List { name: String, count: Scalar, item: Scalar },
}

impl Property {
    fn name(&self) -> &str {
        match self {
            Property::Scalar { name, .. } | Property::List { name, .. } => name,
        }
    }
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

/// Reads the values of a PLY body one at a time, in whichever encoding.
struct Body<'a> {
    bytes: &'a [u8],
    pos: usize,
    enc: Encoding,
}

impl Body<'_> {
    fn next(&mut self, ty: Scalar) -> std::result::Result<f64, String> {
        if self.enc == Encoding::Ascii {
            while self.pos < self.bytes.len() && self.bytes[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            let start = self.pos;
            while self.pos < self.bytes.len() && !self.bytes[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            if start == self.pos {
                return Err("the file ends before all the elements the header announces".into());
            }
            let tok = std::str::from_utf8(&self.bytes[start..self.pos]).map_err(|_| "a value is not text".to_string())?;
            return tok.parse::<f64>().map_err(|_| format!("'{tok}' is not a number"));
        }
        let n = ty.size();
        let Some(b) = self.bytes.get(self.pos..self.pos + n) else {
            return Err("the file ends before all the elements the header announces (truncated?)".into());
        };
        self.pos += n;
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(b);
        if self.enc == Encoding::Big {
            a[..n].reverse();
        }
        Ok(match ty {
            Scalar::I8 => a[0] as i8 as f64,
            Scalar::U8 => a[0] as f64,
            Scalar::I16 => i16::from_le_bytes([a[0], a[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([a[0], a[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(a),
        })
    }
}

fn parse_header(bytes: &[u8]) -> std::result::Result<(Encoding, Vec<Element>, usize), String> {
    if !bytes.starts_with(b"ply") {
        return Err("not a PLY file (it does not start with 'ply')".into());
    }
    let mut pos = 0;
    let mut enc = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let Some(len) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err("the header has no 'end_header' line".into());
        };
        let line = String::from_utf8_lossy(&bytes[pos..pos + len]).trim().to_string();
        pos += len + 1;
        let tok: Vec<&str> = line.split_whitespace().collect();
        match tok.first().copied() {
            Some("end_header") => break,
            None | Some("ply") | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                enc = Some(match tok.get(1).copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::Little,
                    Some("binary_big_endian") => Encoding::Big,
                    other => return Err(format!("unknown PLY format {:?}", other.unwrap_or(""))),
                })
            }
            Some("element") => {
                let (Some(name), Some(count)) = (tok.get(1), tok.get(2).and_then(|c| c.parse::<usize>().ok())) else {
                    return Err(format!("bad element line '{line}'"));
                };
                elements.push(Element { name: name.to_string(), count, props: Vec::new() });
            }
            Some("property") => {
                let Some(el) = elements.last_mut() else {
                    return Err(format!("property before any element: '{line}'"));
                };
                let bad = || format!("bad property line '{line}'");
                let p = if tok.get(1) == Some(&"list") {
                    let count = tok.get(2).and_then(|t| Scalar::parse(t)).ok_or_else(bad)?;
                    let item = tok.get(3).and_then(|t| Scalar::parse(t)).ok_or_else(bad)?;
                    if count.is_float() {
                        return Err(format!("list count of a float type in '{line}'"));
                    }
                    Property::List { name: tok.get(4).ok_or_else(bad)?.to_string(), count, item }
                } else {
                    let ty = tok.get(1).and_then(|t| Scalar::parse(t)).ok_or_else(bad)?;
                    Property::Scalar { name: tok.get(2).ok_or_else(bad)?.to_string(), ty }
                };
                el.props.push(p);
            }
            Some(other) => return Err(format!("unknown header keyword '{other}'")),
        }
    }
    let enc = enc.ok_or("the header has no 'format' line")?;
    Ok((enc, elements, pos))
}

/// A colour value of type `ty` as 8 bits.
fn color_u8(v: f64, ty: Scalar) -> u8 {
    let v = match ty {
        Scalar::F32 | Scalar::F64 => v * 255.0,
        Scalar::U16 => v / 257.0,
        _ => v,
    };
    v.round().clamp(0.0, 255.0) as u8
}

/// Parses a PLY file's bytes into a mesh (see the module doc for what is accepted). The
/// error says what is wrong, without the path.
pub fn parse_ply(bytes: &[u8]) -> std::result::Result<Mesh, String> {
    let (enc, elements, start) = parse_header(bytes)?;
    let mut body = Body { bytes, pos: start, enc };
    let mut mesh = Mesh::default();
    for el in &elements {
        match el.name.as_str() {
            "vertex" => {
                let find = |n: &[&str]| el.props.iter().position(|p| matches!(p, Property::Scalar { name, .. } if n.contains(&name.as_str())));
                let xyz = [find(&["x"]), find(&["y"]), find(&["z"])];
                let nrm = [find(&["nx"]), find(&["ny"]), find(&["nz"])];
                let rgb = [find(&["red", "r", "diffuse_red"]), find(&["green", "g", "diffuse_green"]), find(&["blue", "b", "diffuse_blue"])];
                if xyz.iter().any(|i| i.is_none()) {
                    return Err("the vertex element has no 'x', 'y' and 'z' properties".into());
                }
                let has_n = nrm.iter().all(|i| i.is_some());
                let has_c = rgb.iter().all(|i| i.is_some());
                // the header's count is the file's word: reserve no more than its body can hold
                let least: usize = match enc {
                    Encoding::Ascii => 2 * el.props.len(),
                    _ => el.props.iter().map(|p| match p {
                        Property::Scalar { ty, .. } => ty.size(),
                        Property::List { count, .. } => count.size(),
                    }).sum(),
                };
                mesh.positions.reserve(el.count.min((bytes.len() - body.pos) / least.max(1)));
                let mut vals = vec![0.0f64; el.props.len()];
                for _ in 0..el.count {
                    for (k, p) in el.props.iter().enumerate() {
                        match p {
                            Property::Scalar { ty, .. } => vals[k] = body.next(*ty)?,
                            Property::List { count, item, .. } => {
                                let c = body.next(*count)?;
                                for _ in 0..c.max(0.0) as usize {
                                    body.next(*item)?;
                                }
                            }
                        }
                    }
                    let g = |i: Option<usize>| vals[i.unwrap_or(0)];
                    mesh.positions.push([g(xyz[0]) as f32, g(xyz[1]) as f32, g(xyz[2]) as f32]);
                    if has_n {
                        mesh.normals.push([g(nrm[0]) as f32, g(nrm[1]) as f32, g(nrm[2]) as f32]);
                    }
                    if has_c {
                        let ty = |i: Option<usize>| match &el.props[i.unwrap_or(0)] {
                            Property::Scalar { ty, .. } => *ty,
                            Property::List { item, .. } => *item,
                        };
                        mesh.colors.push([color_u8(g(rgb[0]), ty(rgb[0])), color_u8(g(rgb[1]), ty(rgb[1])), color_u8(g(rgb[2]), ty(rgb[2]))]);
                    }
                }
            }
            "face" => {
                let idx = el
                    .props
                    .iter()
                    .position(|p| matches!(p, Property::List { .. }) && matches!(p.name(), "vertex_indices" | "vertex_index"));
                if idx.is_none() && el.count > 0 {
                    return Err("the face element has no 'vertex_indices' list".into());
                }
                let mut poly: Vec<u32> = Vec::new();
                for f in 0..el.count {
                    for (k, p) in el.props.iter().enumerate() {
                        match p {
                            Property::Scalar { ty, .. } => {
                                body.next(*ty)?;
                            }
                            Property::List { count, item, .. } => {
                                let c = body.next(*count)?;
                                if !(c >= 0.0 && c.fract() == 0.0) {
                                    return Err(format!("face {f}: list length {c}"));
                                }
                                poly.clear();
                                for _ in 0..c as usize {
                                    let v = body.next(*item)?;
                                    if Some(k) == idx {
                                        if !(v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64) {
                                            return Err(format!("face {f}: vertex index {v}"));
                                        }
                                        poly.push(v as u32);
                                    }
                                }
                                if Some(k) == idx {
                                    if poly.len() < 3 {
                                        return Err(format!("face {f} has {} vertices (a face needs 3 or more)", poly.len()));
                                    }
                                    for j in 1..poly.len() - 1 {
                                        mesh.triangles.push([poly[0], poly[j], poly[j + 1]]);
                                    }
                                }
                            }
                        }
                    }
                }
            }
            // an element without properties holds no bytes, whatever its count
            _ if el.props.is_empty() => {}
            _ => {
                for _ in 0..el.count {
                    for p in &el.props {
                        match p {
                            Property::Scalar { ty, .. } => {
                                body.next(*ty)?;
                            }
                            Property::List { count, item, .. } => {
                                let c = body.next(*count)?;
                                for _ in 0..c.max(0.0) as usize {
                                    body.next(*item)?;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    if !elements.iter().any(|e| e.name == "vertex") {
        return Err("the file has no vertex element".into());
    }
    let n = mesh.positions.len();
    if let Some(i) = mesh.triangles.iter().position(|t| t.iter().any(|&v| v as usize >= n)) {
        return Err(format!("triangle {i} {:?} names a vertex past the {n} vertices", mesh.triangles[i]));
    }
    Ok(mesh)
}

/// Reads a PLY mesh or point cloud (see [`parse_ply`]); the error names the file.
pub fn read_ply(path: impl AsRef<Path>) -> Result<Mesh> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    parse_ply(&bytes).map_err(|m| Error::Dataset { path: path.to_path_buf(), message: format!("cannot read PLY: {m}") })
}
