//! Whether each cartilage lies on its own bone and the fibula beside the tibia — what tells
//! two bones' labels apart, or two cartilages'.
//!
//! Swapped labels of two bones, or of two cartilages, still give closed,
//! smoothed meshes and a frame; the run then fails far from the cause or asks the wrong
//! question. On lenhart2015 with femoral and patellar cartilage swapped, `all
//! --then-simulate` stopped at the calibration ("ACL 32.12 N of 37 N at x = 10.0 %"); with
//! femur and tibia swapped, coords asked whether the knee was a left one, or, with the
//! landmarks given, whether they were in scanner millimetres. A cartilage sheet lies on its
//! bone: the median distance of its vertices to that bone is under its thickness, and to
//! any other bone (femur, tibia, patella, fibula) several times more. Where a tissue lies
//! nearer another, [`suspected_swaps`] tries each swap of two labels involved and names those
//! that put every tissue where it belongs.
//!
//! Each distance is the median, over up to [`SAMPLES`] of the tissue's vertices taken at an
//! even stride of their order, of the distance to the nearest vertex of the bone (mm; a
//! kiddo k-d tree of the bone's vertices): on a mesh of 0.4 mm edges it is at most a few
//! tenths of a millimetre above the distance to the surface, which a placement does not need.
//! On lenhart2015 the cartilages lie 0.3–0.7 mm from their bones and 7.1 mm or more from
//! any other (the patellar cartilage from the femur), the fibula 16.3 mm from the tibia and
//! 45.4 mm from the femur; on the demo phantom the cartilages 0.9–1.1 mm from theirs and
//! 6.4 mm or more from any other, the fibula 19.4 and 52.3 mm.

use std::collections::{BTreeMap, BTreeSet};

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use serde::Serialize;

use crate::mesh::measure::signed_volume;
use crate::mesh::TriMesh;
use crate::tissue::Tissue;

/// How many of a tissue's vertices are measured at most.
pub const SAMPLES: usize = 512;

/// The bones a tissue may lie on.
const BONES: [Tissue; 4] = [
    Tissue::Femur,
    Tissue::Tibia,
    Tissue::Patella,
    Tissue::Fibula,
];

/// Each checked tissue and the bone it lies on.
const OWN_BONE: [(Tissue, Tissue); 6] = [
    (Tissue::FemoralCartilage, Tissue::Femur),
    (Tissue::MedialTibialCartilage, Tissue::Tibia),
    (Tissue::LateralTibialCartilage, Tissue::Tibia),
    (Tissue::TibialCartilage, Tissue::Tibia),
    (Tissue::PatellarCartilage, Tissue::Patella),
    (Tissue::Fibula, Tissue::Tibia),
];

/// `frames.json`'s `placement`: for every checked tissue the label map has, its median
/// distance to each bone it has (mm), keyed by names.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Placement(pub BTreeMap<Tissue, BTreeMap<Tissue, f64>>);

/// A tissue nearer another bone than its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Misplaced {
    pub tissue: Tissue,
    pub own: Tissue,
    /// Median distance to its own bone (mm).
    pub own_mm: f64,
    pub nearest: Tissue,
    /// Median distance to the nearest bone (mm).
    pub nearest_mm: f64,
}

/// Measure where each tissue of `meshes` (any frame, mm) lies; `Err` lists those nearer
/// another bone than their own: the femoral, tibial and patellar cartilages, then the fibula.
pub fn check(meshes: &BTreeMap<Tissue, &TriMesh>) -> Result<Placement, Vec<Misplaced>> {
    let trees: BTreeMap<Tissue, ImmutableKdTree<f64, 3>> = BONES
        .iter()
        .filter_map(|b| Some((*b, vertex_tree(meshes.get(b)?)?)))
        .collect();
    let mut placement = BTreeMap::new();
    let mut misplaced = vec![];
    for (tissue, own) in OWN_BONE {
        let Some(mesh) = meshes.get(&tissue).filter(|m| !m.vertices.is_empty()) else {
            continue;
        };
        if !trees.contains_key(&own) {
            continue;
        }
        let distances: BTreeMap<Tissue, f64> = trees
            .iter()
            .filter(|(bone, _)| **bone != tissue)
            .map(|(bone, tree)| (*bone, median_distance(mesh, tree)))
            .collect();
        let (nearest, nearest_mm) = distances
            .iter()
            .map(|(b, d)| (*b, *d))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("the own bone is measured");
        if nearest != own {
            misplaced.push(Misplaced {
                tissue,
                own,
                own_mm: distances[&own],
                nearest,
                nearest_mm,
            });
        }
        placement.insert(tissue, distances);
    }
    if misplaced.is_empty() {
        Ok(Placement(placement))
    } else {
        Err(misplaced)
    }
}

/// A k-d tree of `mesh`'s vertices; `None` without vertices.
pub(crate) fn vertex_tree(mesh: &TriMesh) -> Option<ImmutableKdTree<f64, 3>> {
    let points: Vec<[f64; 3]> = mesh.vertices.iter().map(|p| [p.x, p.y, p.z]).collect();
    ImmutableKdTree::new_from_slice(&points).ok()
}

/// The median, over up to [`SAMPLES`] of `mesh`'s vertices at an even stride of their order,
/// of the distance to the nearest vertex of `tree` (mm). `mesh` has vertices.
pub(crate) fn median_distance(mesh: &TriMesh, tree: &ImmutableKdTree<f64, 3>) -> f64 {
    let stride = mesh.vertices.len().div_ceil(SAMPLES);
    let mut each: Vec<f64> = mesh
        .vertices
        .iter()
        .step_by(stride)
        .map(|p| {
            tree.query(&[p.x, p.y, p.z])
                .nearest_one::<SquaredEuclidean<f64>>()
                .execute()
                .distance
                .sqrt()
        })
        .collect();
    each.sort_by(f64::total_cmp);
    each[each.len() / 2]
}

/// A cartilage enclosing at least the volume of the bone it lies on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Oversized {
    pub cartilage: Tissue,
    /// Enclosed volume (mm³).
    pub cartilage_mm3: f64,
    pub bone: Tissue,
    /// Enclosed volume (mm³).
    pub bone_mm3: f64,
}

/// The cartilages of `meshes` not smaller than their bones: a bone's label and its
/// cartilage's swapped, which the distances cannot tell (the two meshes touch either way).
/// On lenhart2015's masks each bone holds 5–116 times its cartilage's volume (the patella
/// 13,500 mm³ against 2,580 mm³, the tibia 121,400 mm³ against 1,050 mm³ medially).
pub fn oversized(meshes: &BTreeMap<Tissue, &TriMesh>) -> Vec<Oversized> {
    let volume = |t: &Tissue| meshes.get(t).map(|m| signed_volume(m).abs());
    OWN_BONE
        .iter()
        .filter(|(tissue, _)| *tissue != Tissue::Fibula)
        .filter_map(|(cartilage, bone)| {
            let (cartilage_mm3, bone_mm3) = (volume(cartilage)?, volume(bone)?);
            (cartilage_mm3 >= bone_mm3).then_some(Oversized {
                cartilage: *cartilage,
                cartilage_mm3,
                bone: *bone,
                bone_mm3,
            })
        })
        .collect()
}

/// The pairs of labels whose swap puts every tissue of `meshes` where it belongs: each pair
/// of the tissues `misplaced` names (the misplaced ones, their own bones and the bones they
/// lie nearest) tried in turn, in [`Tissue`] order.
pub fn suspected_swaps(
    meshes: &BTreeMap<Tissue, &TriMesh>,
    misplaced: &[Misplaced],
) -> Vec<(Tissue, Tissue)> {
    let named: BTreeSet<Tissue> = misplaced
        .iter()
        .flat_map(|m| [m.tissue, m.own, m.nearest])
        .filter(|t| meshes.contains_key(t))
        .collect();
    pairs(&named.into_iter().collect::<Vec<_>>())
        .into_iter()
        .filter(|(a, b)| {
            let mut swapped = meshes.clone();
            swapped.insert(*a, meshes[b]);
            swapped.insert(*b, meshes[a]);
            check(&swapped).is_ok()
        })
        .collect()
}

/// Every pair of `items` (each once, in their order): the swaps a check tries, or two swaps
/// tried together.
pub(crate) fn pairs<T: Copy>(items: &[T]) -> Vec<(T, T)> {
    items
        .iter()
        .enumerate()
        .flat_map(|(i, a)| items[i + 1..].iter().map(move |b| (*a, *b)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::icosphere;
    use nalgebra::Point3;

    /// Bones as spheres, each cartilage a sphere 1–1.5 mm outside its bone's, the fibula beside
    /// the tibia.
    fn knee() -> BTreeMap<Tissue, TriMesh> {
        let at = |x: f64, y: f64, r: f64| icosphere(Point3::new(x, y, 0.0), r, 3);
        BTreeMap::from([
            (Tissue::Femur, at(0.0, 0.0, 30.0)),
            (Tissue::FemoralCartilage, at(0.0, 0.0, 31.0)),
            (Tissue::Tibia, at(70.0, 0.0, 30.0)),
            (Tissue::MedialTibialCartilage, at(70.0, 0.0, 31.0)),
            (Tissue::LateralTibialCartilage, at(70.0, 0.0, 31.5)),
            (Tissue::Fibula, at(75.0, 42.0, 10.0)),
            (Tissue::Patella, at(-5.0, -50.0, 12.0)),
            (Tissue::PatellarCartilage, at(-5.0, -50.0, 13.0)),
        ])
    }

    fn check_of(meshes: &BTreeMap<Tissue, TriMesh>) -> Result<Placement, Vec<Misplaced>> {
        check(&meshes.iter().map(|(t, m)| (*t, m)).collect())
    }

    /// The knee with the meshes of `a` and `b` under each other's label.
    fn swapped(a: Tissue, b: Tissue) -> BTreeMap<Tissue, TriMesh> {
        let mut meshes = knee();
        let mesh_a = meshes.remove(&a).unwrap();
        let mesh_b = meshes.insert(b, mesh_a).unwrap();
        meshes.insert(a, mesh_b);
        meshes
    }

    fn swaps_of(
        meshes: &BTreeMap<Tissue, TriMesh>,
        misplaced: &[Misplaced],
    ) -> Vec<(Tissue, Tissue)> {
        suspected_swaps(&meshes.iter().map(|(t, m)| (*t, m)).collect(), misplaced)
    }

    #[test]
    fn each_tissue_is_measured_against_every_bone() {
        let Placement(placement) = check_of(&knee()).unwrap();
        assert_eq!(placement.len(), 5);
        assert!(placement.values().all(|bones| bones.len() >= 3));
        let femoral = &placement[&Tissue::FemoralCartilage];
        // Concentric icospheres of one subdivision share their vertices' directions.
        assert!((femoral[&Tissue::Femur] - 1.0).abs() < 1e-9, "{femoral:?}");
        assert!(femoral[&Tissue::Tibia] > 8.0, "{femoral:?}");
        assert!(!placement[&Tissue::Fibula].contains_key(&Tissue::Fibula));
    }

    #[test]
    fn swapped_bones_are_named_as_a_pair() {
        let swapped = swapped(Tissue::Femur, Tissue::Tibia);
        let misplaced = check_of(&swapped).unwrap_err();
        let tissues: Vec<Tissue> = misplaced.iter().map(|m| m.tissue).collect();
        assert_eq!(
            tissues,
            [
                Tissue::FemoralCartilage,
                Tissue::MedialTibialCartilage,
                Tissue::LateralTibialCartilage,
                Tissue::Fibula
            ]
        );
        // Swapping one cartilage with the femoral one would leave the others misplaced.
        assert_eq!(
            swaps_of(&swapped, &misplaced),
            [(Tissue::Femur, Tissue::Tibia)]
        );
    }

    #[test]
    fn swapped_patella_and_fibula_are_named_as_a_pair() {
        let swapped = swapped(Tissue::Patella, Tissue::Fibula);
        let misplaced = check_of(&swapped).unwrap_err();
        let tissues: Vec<Tissue> = misplaced.iter().map(|m| m.tissue).collect();
        assert_eq!(tissues, [Tissue::PatellarCartilage, Tissue::Fibula]);
        assert_eq!(
            swaps_of(&swapped, &misplaced),
            [(Tissue::Patella, Tissue::Fibula)]
        );
    }

    #[test]
    fn swapped_cartilages_are_named_as_a_pair() {
        let swapped = swapped(Tissue::FemoralCartilage, Tissue::PatellarCartilage);
        let misplaced = check_of(&swapped).unwrap_err();
        assert_eq!(misplaced.len(), 2, "{misplaced:?}");
        assert_eq!(
            (misplaced[0].tissue, misplaced[0].nearest),
            (Tissue::FemoralCartilage, Tissue::Patella)
        );
        // Femur and patella each hold one cartilage: the bones' swap explains it as well.
        assert_eq!(
            swaps_of(&swapped, &misplaced),
            [
                (Tissue::Femur, Tissue::Patella),
                (Tissue::FemoralCartilage, Tissue::PatellarCartilage)
            ]
        );
    }

    #[test]
    fn a_cartilage_as_large_as_its_bone_is_oversized() {
        let bone = icosphere(Point3::origin(), 30.0, 3);
        let cartilage = icosphere(Point3::new(0.0, 0.0, 30.0), 8.0, 3);
        let oversized_of = |bone: &TriMesh, cartilage: &TriMesh| {
            oversized(&BTreeMap::from([
                (Tissue::Femur, bone),
                (Tissue::FemoralCartilage, cartilage),
            ]))
        };
        assert!(oversized_of(&bone, &cartilage).is_empty());
        let found = oversized_of(&cartilage, &bone);
        assert_eq!(found.len(), 1);
        assert_eq!(
            (found[0].cartilage, found[0].bone),
            (Tissue::FemoralCartilage, Tissue::Femur)
        );
        // 4/3 π r³, less the icosphere's faceting (0.9 % at three subdivisions).
        let sphere = 4.0 / 3.0 * std::f64::consts::PI * 30.0_f64.powi(3);
        assert!(
            (found[0].cartilage_mm3 / sphere - 0.991).abs() < 0.002,
            "{found:?}"
        );
    }

    #[test]
    fn a_cartilage_on_no_bone_of_its_own_has_no_partner() {
        let mut meshes = knee();
        meshes.insert(
            Tissue::LateralTibialCartilage,
            icosphere(Point3::new(0.0, 0.0, 0.0), 31.0, 3),
        );
        let misplaced = check_of(&meshes).unwrap_err();
        assert_eq!(misplaced.len(), 1);
        assert_eq!(misplaced[0].nearest, Tissue::Femur);
        assert!(misplaced[0].own_mm > 30.0, "{misplaced:?}");
        assert!(swaps_of(&meshes, &misplaced).is_empty());
    }
}
