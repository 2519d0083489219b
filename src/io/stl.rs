//! STL reading and writing. ASCII is the protocol's format and the default; binary is smaller.
//! STL stores f32: meshes are f64 inside and converted only here.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::mesh::TriMesh;

/// STL flavour for written meshes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StlFormat {
    #[default]
    Ascii,
    Binary,
}

fn facet_normal(mesh: &TriMesh, t: usize) -> [f32; 3] {
    let [a, b, c] = mesh.corners(t);
    let n = (b - a).cross(&(c - a));
    let len = n.norm();
    if len > 0.0 {
        [(n.x / len) as f32, (n.y / len) as f32, (n.z / len) as f32]
    } else {
        [0.0; 3]
    }
}

/// Encode `mesh` as STL bytes.
pub fn encode(mesh: &TriMesh, name: &str, format: StlFormat) -> Vec<u8> {
    match format {
        StlFormat::Ascii => {
            let mut s = String::with_capacity(64 + mesh.triangles.len() * 260);
            let _ = writeln!(s, "solid {name}");
            for t in 0..mesh.triangles.len() {
                let n = facet_normal(mesh, t);
                let _ = writeln!(s, "  facet normal {:e} {:e} {:e}", n[0], n[1], n[2]);
                s.push_str("    outer loop\n");
                for p in mesh.corners(t) {
                    let _ = writeln!(
                        s,
                        "      vertex {:e} {:e} {:e}",
                        p.x as f32, p.y as f32, p.z as f32
                    );
                }
                s.push_str("    endloop\n  endfacet\n");
            }
            let _ = writeln!(s, "endsolid {name}");
            s.into_bytes()
        }
        StlFormat::Binary => {
            let triangles: Vec<stl_io::Triangle> = (0..mesh.triangles.len())
                .map(|t| {
                    let c = mesh.corners(t);
                    let v =
                        |p: Point3<f64>| stl_io::Vertex::new([p.x as f32, p.y as f32, p.z as f32]);
                    stl_io::Triangle {
                        normal: stl_io::Normal::new(facet_normal(mesh, t)),
                        vertices: [v(c[0]), v(c[1]), v(c[2])],
                    }
                })
                .collect();
            let mut bytes = Vec::with_capacity(84 + 50 * triangles.len());
            stl_io::write_stl(&mut bytes, triangles.iter()).expect("writing to memory");
            bytes
        }
    }
}

/// Write `mesh` to `path` atomically.
pub fn write(path: &Path, mesh: &TriMesh, name: &str, format: StlFormat) -> std::io::Result<()> {
    crate::io::atomic::write_bytes(path, &encode(mesh, name, format))
}

/// Read an ASCII or binary STL, welding identical vertices.
pub fn read(path: &Path) -> std::io::Result<TriMesh> {
    parse(&std::fs::read(path)?)
}

/// An ASCII or binary STL's `bytes` as a mesh, identical vertices welded. A coordinate that is
/// not a finite number is refused, naming the facet (binary STL stores any f32, NaN too; a
/// NaN vertex would slip through the contact queries, every comparison with it false).
pub fn parse(bytes: &[u8]) -> std::io::Result<TriMesh> {
    let not_finite = |what: String| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{what}: expected finite coordinates (mm)"),
        )
    };
    let indexed = stl_io::read_stl(&mut std::io::Cursor::new(bytes)).map_err(|e| {
        // stl_io's ASCII reader refuses NaN and infinity itself, in words of its own; its
        // binary reader says only that the buffer ran out.
        if e.to_string().contains("finite") {
            not_finite("a vertex coordinate is not a finite number".into())
        } else if e.kind() == std::io::ErrorKind::UnexpectedEof {
            cut_short(bytes).unwrap_or(e)
        } else {
            e
        }
    })?;
    let finite = |v: usize| (0..3).all(|a| indexed.vertices[v][a].is_finite());
    if let Some((facet, v)) = indexed
        .faces
        .iter()
        .enumerate()
        .find_map(|(i, f)| f.vertices.iter().find(|&&v| !finite(v)).map(|&v| (i, v)))
    {
        let [x, y, z] = [0, 1, 2].map(|a| indexed.vertices[v][a]);
        return Err(not_finite(format!(
            "facet {} (counting from 1) has the vertex ({x}, {y}, {z})",
            facet + 1
        )));
    }
    Ok(TriMesh {
        vertices: indexed
            .vertices
            .iter()
            .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
            .collect(),
        triangles: indexed
            .faces
            .iter()
            .map(|f| f.vertices.map(|v| v as u32))
            .collect(),
    })
}

/// Why a binary STL ran out early: its header's triangle count against its length (84 bytes
/// of header and count, then 50 a triangle); `None` if they agree.
fn cut_short(bytes: &[u8]) -> Option<std::io::Error> {
    let message = match bytes.get(80..84) {
        None => format!(
            "the file has {} bytes: expected an ASCII STL or a binary one of at least 84",
            bytes.len()
        ),
        Some(count) => {
            let triangles = u32::from_le_bytes(count.try_into().ok()?);
            let expected = 84 + 50 * u64::from(triangles);
            if expected == bytes.len() as u64 {
                return None;
            }
            format!(
                "its header gives {triangles} triangles, {expected} bytes in all, and the file \
                 has {}: expected a whole binary STL",
                bytes.len()
            )
        }
    };
    Some(std::io::Error::new(
        std::io::ErrorKind::InvalidData,
        message,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::measure;

    #[test]
    fn both_formats_round_trip() {
        let cube = measure::tests::unit_cube();
        let dir = std::env::temp_dir().join(format!("kneeprep-stl-{}", std::process::id()));
        for format in [StlFormat::Ascii, StlFormat::Binary] {
            let path = dir.join(format!("{format:?}.stl"));
            write(&path, &cube, "cube", format).unwrap();
            let back = read(&path).unwrap();
            assert_eq!(back.triangles.len(), 12);
            assert_eq!(back.vertices.len(), 8);
            assert!((measure::signed_volume(&back) - 1.0).abs() < 1e-9);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_binary_stl_cut_short_says_how_many_bytes_it_should_have() {
        let bytes = encode(&measure::tests::unit_cube(), "cube", StlFormat::Binary);
        assert_eq!(bytes.len(), 84 + 50 * 12);
        let message = parse(&bytes[..400]).unwrap_err().to_string();
        assert!(
            message
                .contains("its header gives 12 triangles, 684 bytes in all, and the file has 400"),
            "{message}"
        );
        let message = parse(&bytes[..50]).unwrap_err().to_string();
        assert!(message.contains("the file has 50 bytes"), "{message}");
    }

    #[test]
    fn a_coordinate_that_is_not_a_number_is_refused_in_either_format() {
        let cube = measure::tests::unit_cube();
        for (bad, shown) in [(f64::NAN, "NaN"), (f64::INFINITY, "inf")] {
            let mut broken = cube.clone();
            let corner = broken.triangles[4][1] as usize;
            broken.vertices[corner].y = bad;
            let binary = parse(&encode(&broken, "cube", StlFormat::Binary)).unwrap_err();
            assert_eq!(binary.kind(), std::io::ErrorKind::InvalidData);
            let message = binary.to_string();
            assert!(
                message.contains("expected finite coordinates (mm)"),
                "{message}"
            );
            assert!(message.contains(shown), "{message}");
            let first = cube
                .triangles
                .iter()
                .position(|t| t.contains(&(corner as u32)));
            assert!(
                message.contains(&format!("facet {} ", first.unwrap() + 1)),
                "{message}"
            );
            let ascii = parse(&encode(&broken, "cube", StlFormat::Ascii)).unwrap_err();
            assert!(ascii.to_string().contains("not a finite number"), "{ascii}");
        }
    }
}
