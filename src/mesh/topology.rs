//! Topological checks: closed, 2-manifold, consistently wound, connected components.

use serde::Serialize;

use super::{measure, TriMesh};

/// What [`check`] found. A mesh is good for kneeprep when [`MeshCheck::is_closed_manifold`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeshCheck {
    /// Every edge is shared by exactly two triangles.
    pub watertight: bool,
    /// No edge has more than two triangles and every vertex's triangles form one fan.
    pub manifold: bool,
    /// Every interior edge is traversed once in each direction.
    pub consistently_oriented: bool,
    /// Edge-connected components of triangles.
    pub components: usize,
    pub boundary_edges: usize,
    pub nonmanifold_edges: usize,
    pub nonmanifold_vertices: usize,
    /// Triangles with a repeated vertex index or an area below `1e-12` × the mean area.
    pub degenerate_triangles: usize,
    /// Triangles with the same vertex set as another.
    pub duplicate_triangles: usize,
}

impl MeshCheck {
    /// Closed, manifold, consistently wound, without degenerate or duplicate triangles.
    pub fn is_closed_manifold(&self) -> bool {
        self.watertight
            && self.manifold
            && self.consistently_oriented
            && self.degenerate_triangles == 0
            && self.duplicate_triangles == 0
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let grand = parent[parent[x as usize] as usize];
        parent[x as usize] = grand;
        x = grand;
    }
    x
}

/// (low vertex, high vertex, triangle, traversed low → high) for every triangle edge, sorted.
fn sorted_edges(mesh: &TriMesh) -> Vec<(u32, u32, u32, bool)> {
    let mut edges = Vec::with_capacity(3 * mesh.triangles.len());
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (tri[e], tri[(e + 1) % 3]);
            edges.push((a.min(b), a.max(b), t as u32, a < b));
        }
    }
    edges.sort_unstable();
    edges
}

/// Runs of equal undirected edges in `edges` (as from [`sorted_edges`]).
fn edge_groups(edges: &[(u32, u32, u32, bool)]) -> impl Iterator<Item = &[(u32, u32, u32, bool)]> {
    edges.chunk_by(|a, b| a.0 == b.0 && a.1 == b.1)
}

/// Edge-connected component of every triangle, numbered 0.. in order of first triangle.
pub fn triangle_components(mesh: &TriMesh) -> (Vec<u32>, usize) {
    let n_tri = mesh.triangles.len();
    let mut parent: Vec<u32> = (0..n_tri as u32).collect();
    let edges = sorted_edges(mesh);
    for group in edge_groups(&edges) {
        for e in &group[1..] {
            let (ra, rb) = (find(&mut parent, group[0].2), find(&mut parent, e.2));
            if ra != rb {
                parent[ra.max(rb) as usize] = ra.min(rb);
            }
        }
    }
    let mut id = vec![u32::MAX; n_tri];
    let mut count = 0;
    let mut component = vec![0u32; n_tri];
    for (t, c) in component.iter_mut().enumerate() {
        let root = find(&mut parent, t as u32) as usize;
        if id[root] == u32::MAX {
            id[root] = count;
            count += 1;
        }
        *c = id[root];
    }
    (component, count as usize)
}

/// The component with the largest enclosed volume, with unused vertices dropped.
pub fn largest_component(mesh: &TriMesh) -> TriMesh {
    let (component, count) = triangle_components(mesh);
    if count <= 1 {
        return mesh.clone();
    }
    let mut volume = vec![0.0; count];
    for (t, &c) in component.iter().enumerate() {
        let [a, b, p] = mesh.corners(t);
        volume[c as usize] += a.coords.dot(&b.coords.cross(&p.coords)) / 6.0;
    }
    let best = (0..count)
        .max_by(|&a, &b| volume[a].abs().total_cmp(&volume[b].abs()))
        .unwrap_or(0) as u32;
    let mut remap = vec![u32::MAX; mesh.vertices.len()];
    let mut out = TriMesh::default();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if component[t] != best {
            continue;
        }
        out.triangles.push(tri.map(|v| {
            if remap[v as usize] == u32::MAX {
                remap[v as usize] = out.vertices.len() as u32;
                out.vertices.push(mesh.vertices[v as usize]);
            }
            remap[v as usize]
        }));
    }
    out
}

/// Check the topology of `mesh`. O(T log T) in the triangle count.
pub fn check(mesh: &TriMesh) -> MeshCheck {
    let n_tri = mesh.triangles.len();
    let edges = sorted_edges(mesh);
    let (mut boundary, mut nonmanifold, mut misoriented) = (0, 0, 0);
    for group in edge_groups(&edges) {
        match group.len() {
            1 => boundary += 1,
            2 => {
                if group[0].3 == group[1].3 {
                    misoriented += 1;
                }
            }
            _ => nonmanifold += 1,
        }
    }
    let (_, components) = triangle_components(mesh);
    let nonmanifold_vertices = count_nonmanifold_vertices(mesh);

    let mean_area = if n_tri > 0 {
        measure::area(mesh) / n_tri as f64
    } else {
        0.0
    };
    let degenerate_triangles = (0..n_tri)
        .filter(|&t| {
            let [a, b, c] = mesh.triangles[t];
            a == b || b == c || a == c || measure::triangle_area(mesh, t) <= 1e-12 * mean_area
        })
        .count();
    let mut keys: Vec<[u32; 3]> = mesh
        .triangles
        .iter()
        .map(|t| {
            let mut k = *t;
            k.sort_unstable();
            k
        })
        .collect();
    keys.sort_unstable();
    let duplicate_triangles = keys.windows(2).filter(|w| w[0] == w[1]).count();

    MeshCheck {
        watertight: boundary == 0 && nonmanifold == 0 && n_tri > 0,
        manifold: nonmanifold == 0 && nonmanifold_vertices == 0,
        consistently_oriented: misoriented == 0,
        components,
        boundary_edges: boundary,
        nonmanifold_edges: nonmanifold,
        nonmanifold_vertices,
        degenerate_triangles,
        duplicate_triangles,
    }
}

/// Vertices whose incident triangles do not form a single fan (open or closed).
fn count_nonmanifold_vertices(mesh: &TriMesh) -> usize {
    let n_vert = mesh.vertices.len();
    let mut offsets = vec![0usize; n_vert + 1];
    for tri in &mesh.triangles {
        for &v in tri {
            offsets[v as usize + 1] += 1;
        }
    }
    for v in 0..n_vert {
        offsets[v + 1] += offsets[v];
    }
    // Link edge (b, c) of triangle (v, b, c) at vertex v, grouped by v.
    let mut link = vec![(0u32, 0u32); offsets[n_vert]];
    let mut fill = offsets.clone();
    for tri in &mesh.triangles {
        for e in 0..3 {
            let v = tri[e] as usize;
            link[fill[v]] = (tri[(e + 1) % 3], tri[(e + 2) % 3]);
            fill[v] += 1;
        }
    }
    let mut bad = 0;
    for v in 0..n_vert {
        let fan = &mut link[offsets[v]..offsets[v + 1]];
        if fan.len() < 2 {
            bad += usize::from(fan.len() == 1);
            continue;
        }
        fan.sort_unstable();
        // A fan is one chain of link edges b→c, c→d, … ; it may close on itself.
        let starts_unique = fan.windows(2).all(|w| w[0].0 != w[1].0);
        if !starts_unique {
            bad += 1;
            continue;
        }
        let next = |from: u32, fan: &[(u32, u32)]| {
            fan.binary_search_by_key(&from, |e| e.0)
                .ok()
                .map(|i| fan[i].1)
        };
        // Walk back to the start of an open fan (or any point of a closed one).
        let mut first = fan[0].0;
        let ends: Vec<u32> = fan.iter().map(|e| e.1).collect();
        if let Some(open_start) = fan.iter().map(|e| e.0).find(|s| !ends.contains(s)) {
            first = open_start;
        }
        let mut steps = 0;
        let mut at = first;
        while let Some(to) = next(at, fan) {
            steps += 1;
            at = to;
            if at == first || steps > fan.len() {
                break;
            }
        }
        if steps != fan.len() {
            bad += 1;
        }
    }
    bad
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::measure::tests::unit_cube;

    #[test]
    fn cube_is_closed_manifold() {
        let c = check(&unit_cube());
        assert!(c.is_closed_manifold(), "{c:?}");
        assert_eq!(c.components, 1);
    }

    #[test]
    fn defects_are_found() {
        let mut open = unit_cube();
        open.triangles.pop();
        let c = check(&open);
        assert!(!c.watertight);
        assert_eq!(c.boundary_edges, 3);

        let mut flipped = unit_cube();
        flipped.triangles[0].swap(1, 2);
        assert!(!check(&flipped).consistently_oriented);

        let mut doubled = unit_cube();
        doubled.triangles.push(doubled.triangles[0]);
        let c = check(&doubled);
        assert_eq!(c.duplicate_triangles, 1);
        assert!(!c.manifold);

        // Two cubes sharing one corner vertex: edges fine, the vertex is not.
        let mut pinched = unit_cube();
        let second = unit_cube();
        let offset = pinched.vertices.len() as u32 - 1; // reuse vertex 7 as the other's 0
        for p in &second.vertices[1..] {
            pinched
                .vertices
                .push(p + nalgebra::Vector3::new(1.0, 1.0, 1.0));
        }
        for t in &second.triangles {
            pinched
                .triangles
                .push(t.map(|v| if v == 0 { 7 } else { v + offset }));
        }
        let c = check(&pinched);
        assert!(c.watertight && !c.manifold, "{c:?}");
        assert_eq!(c.nonmanifold_vertices, 1);
        assert_eq!(c.components, 2);
    }
}
