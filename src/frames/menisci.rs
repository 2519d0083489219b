//! Whether each meniscus is one and each tibial cartilage a plate — what tells their labels
//! apart, which [`super::placement`] cannot: all four lie on the tibia.
//!
//! A meniscus is a ring (a C or an O) standing on the rim of the tibial plateau, on the
//! cartilage's edge; a tibial cartilage is a plate lying on the bone. Two measures tell
//! them apart:
//! - the median distance of its vertices to the tibia, measured as [`super::placement`]
//!   measures a cartilage's to its bone (mm); the ring stands up off the bone, the plate lies
//!   on it;
//! - its hollowness: the distance from the centroid of its vertices to its nearest vertex,
//!   over the RMS distance of the vertices from the centroid (no unit). The centroid of a
//!   ring lies in its hole (1 for a thin circle), that of a plate on the plate (near 0).
//!
//! A meniscus must be farther from the tibia *or* hollower than each tibial cartilage; one
//! that is neither ([`contradictions`]) has a plate's shape and place, and that plate a
//! meniscus's. Both measures must contradict the labels before the run stops, so that an
//! unusual meniscus (torn, flattened) is not mistaken for a swap on one of them. On
//! lenhart2015's smoothed meshes the menisci lie 3.0 (medial) and 3.6 mm (lateral) from the
//! tibia with hollowness 0.30 and 0.38, the tibial cartilages 0.28 and 0.32 mm with 0.01 and
//! 0.16; on the demo phantom the menisci 1.8 and 1.9 mm with 0.54 and 0.71, the cartilages
//! 1.1 mm with 0.02 and 0.11.
//!
//! A tibial cartilage given as one label (`tibial_cartilage`, two plates) has the hole
//! between its plates, so it is not measured.

use std::collections::BTreeMap;

use kiddo::SquaredEuclidean;
use nalgebra::{Point3, Vector3};
use serde::Serialize;

use super::placement::{median_distance, pairs, vertex_tree};
use crate::mesh::TriMesh;
use crate::tissue::Tissue;

const MENISCI: [Tissue; 2] = [Tissue::MedialMeniscus, Tissue::LateralMeniscus];
const PLATES: [Tissue; 2] = [
    Tissue::MedialTibialCartilage,
    Tissue::LateralTibialCartilage,
];

/// What tells a meniscus from a tibial cartilage (see the module's documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Shape {
    /// Median distance of its vertices to the tibia's nearest vertex (mm).
    pub tibia_mm: f64,
    /// Distance from the centroid of its vertices to its nearest vertex (mm).
    pub hole_mm: f64,
    /// RMS distance of its vertices from their centroid (mm).
    pub radius_mm: f64,
    /// `hole_mm / radius_mm`.
    pub hollowness: f64,
}

impl Shape {
    /// Whether this (labelled a meniscus) is neither farther from the tibia nor hollower than
    /// `plate` (labelled a tibial cartilage).
    fn contradicts(&self, plate: &Shape) -> bool {
        self.tibia_mm < plate.tibia_mm && self.hollowness < plate.hollowness
    }
}

/// `frames.json`'s `meniscus_shapes`: each meniscus's and tibial cartilage's [`Shape`].
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Shapes(pub BTreeMap<Tissue, Shape>);

/// A meniscus with a tibial cartilage's shape and place, beside that cartilage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contradiction {
    pub meniscus: Tissue,
    pub cartilage: Tissue,
}

/// The [`Shape`]s of the menisci and of the medial and lateral tibial cartilage of `meshes`
/// (any frame, mm); none without a tibia.
pub fn measure(meshes: &BTreeMap<Tissue, &TriMesh>) -> Shapes {
    let Some(tibia) = meshes.get(&Tissue::Tibia).and_then(|m| vertex_tree(m)) else {
        return Shapes::default();
    };
    Shapes(
        MENISCI
            .iter()
            .chain(&PLATES)
            .filter_map(|t| {
                let mesh = meshes.get(t).filter(|m| !m.vertices.is_empty())?;
                let tree = vertex_tree(mesh)?;
                let n = mesh.vertices.len() as f64;
                let centroid = Point3::from(
                    mesh.vertices
                        .iter()
                        .fold(Vector3::zeros(), |sum, p| sum + p.coords)
                        / n,
                );
                let hole_mm = tree
                    .query(&[centroid.x, centroid.y, centroid.z])
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute()
                    .distance
                    .sqrt();
                let radius_mm = (mesh
                    .vertices
                    .iter()
                    .map(|p| (p - centroid).norm_squared())
                    .sum::<f64>()
                    / n)
                    .sqrt();
                Some((
                    *t,
                    Shape {
                        tibia_mm: median_distance(mesh, &tibia),
                        hole_mm,
                        radius_mm,
                        hollowness: hole_mm / radius_mm,
                    },
                ))
            })
            .collect(),
    )
}

/// Every pair of a meniscus and a tibial cartilage of `shapes` whose shapes contradict their
/// labels, in [`Tissue`] order.
pub fn contradictions(shapes: &Shapes) -> Vec<Contradiction> {
    let Shapes(shapes) = shapes;
    MENISCI
        .iter()
        .flat_map(|m| PLATES.iter().map(move |c| (*m, *c)))
        .filter_map(|(meniscus, cartilage)| {
            shapes
                .get(&meniscus)?
                .contradicts(shapes.get(&cartilage)?)
                .then_some(Contradiction {
                    meniscus,
                    cartilage,
                })
        })
        .collect()
}

/// The swaps of labels among the menisci and tibial cartilages `contradictions` names that
/// leave none: each pair whose swap alone does, in [`Tissue`] order; if none, each two
/// disjoint pairs swapped together (both menisci's labels the plates', say), which side the
/// shapes cannot tell.
pub fn suspected_swaps(
    shapes: &Shapes,
    contradictions: &[Contradiction],
) -> Vec<Vec<(Tissue, Tissue)>> {
    let mut named: Vec<Tissue> = contradictions
        .iter()
        .flat_map(|c| [c.meniscus, c.cartilage])
        .collect();
    named.sort();
    named.dedup();
    let candidates = pairs(&named);
    let resolves = |swaps: &[(Tissue, Tissue)]| {
        let mut swapped = shapes.0.clone();
        for (a, b) in swaps {
            swapped.insert(*a, shapes.0[b]);
            swapped.insert(*b, shapes.0[a]);
        }
        self::contradictions(&Shapes(swapped)).is_empty()
    };
    let single: Vec<Vec<(Tissue, Tissue)>> = candidates
        .iter()
        .filter(|p| resolves(&[**p]))
        .map(|p| vec![*p])
        .collect();
    if !single.is_empty() {
        return single;
    }
    pairs(&candidates)
        .into_iter()
        .filter(|((a, b), (c, d))| a != c && a != d && b != c && b != d)
        .map(|(p, q)| vec![p, q])
        .filter(|two| resolves(two))
        .collect()
}

/// The `contradictions` whose meniscus one of `swaps`' alternatives relabels: those the swaps
/// explain. A swap that leaves the contradictions resolved relabels a meniscus, and any
/// contradiction of a meniscus it leaves alone compares it with a ring under a plate's label —
/// true, but beside the point. All of them where no alternative names a meniscus.
pub fn explained(
    contradictions: &[Contradiction],
    swaps: &[Vec<(Tissue, Tissue)>],
) -> Vec<Contradiction> {
    let relabelled = |t: Tissue| swaps.iter().flatten().any(|(a, b)| *a == t || *b == t);
    let explained: Vec<Contradiction> = contradictions
        .iter()
        .filter(|c| relabelled(c.meniscus))
        .copied()
        .collect();
    if explained.is_empty() {
        contradictions.to_vec()
    } else {
        explained
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::icosphere;

    /// A ring about the z axis through `centre`: radius `big` to the middle of its tube, the
    /// tube's radius `small`.
    fn ring(centre: Point3<f64>, big: f64, small: f64) -> TriMesh {
        let (around, across) = (72, 16);
        let angle = |i: u32, n: u32| f64::from(i) * std::f64::consts::TAU / f64::from(n);
        let vertices = (0..around)
            .flat_map(|i| (0..across).map(move |j| (angle(i, around), angle(j, across))))
            .map(|(u, v)| {
                let r = big + small * v.cos();
                centre + Vector3::new(r * u.cos(), r * u.sin(), small * v.sin())
            })
            .collect();
        let at = |i: u32, j: u32| (i % around) * across + j % across;
        let triangles = (0..around)
            .flat_map(|i| (0..across).map(move |j| (i, j)))
            .flat_map(|(i, j)| {
                [
                    [at(i, j), at(i + 1, j), at(i + 1, j + 1)],
                    [at(i, j), at(i + 1, j + 1), at(i, j + 1)],
                ]
            })
            .collect();
        TriMesh {
            vertices,
            triangles,
        }
    }

    /// A lens `half` mm thick about `centre`, `radius` wide.
    fn plate(centre: Point3<f64>, radius: f64, half: f64) -> TriMesh {
        let mut mesh = icosphere(Point3::origin(), 1.0, 3);
        mesh.map_vertices(|p| centre + Vector3::new(p.x * radius, p.y * radius, p.z * half));
        mesh
    }

    /// A tibia whose top lies at z = 0, a plate on it each side, and a ring standing on each
    /// plate's rim.
    fn plateau() -> BTreeMap<Tissue, TriMesh> {
        let mut tibia = icosphere(Point3::origin(), 1.0, 4);
        tibia.map_vertices(|p| Point3::new(p.x * 40.0, p.y * 30.0, p.z * 15.0 - 15.0));
        BTreeMap::from([
            (Tissue::Tibia, tibia),
            (
                Tissue::MedialTibialCartilage,
                plate(Point3::new(-20.0, 0.0, 1.5), 10.0, 1.5),
            ),
            (
                Tissue::LateralTibialCartilage,
                plate(Point3::new(20.0, 0.0, 2.0), 10.0, 2.0),
            ),
            (
                Tissue::MedialMeniscus,
                ring(Point3::new(-20.0, 0.0, 5.0), 12.0, 3.0),
            ),
            (
                Tissue::LateralMeniscus,
                ring(Point3::new(20.0, 0.0, 5.0), 11.0, 3.0),
            ),
        ])
    }

    fn shapes_of(meshes: &BTreeMap<Tissue, TriMesh>) -> Shapes {
        measure(&meshes.iter().map(|(t, m)| (*t, m)).collect())
    }

    #[test]
    fn rings_stand_off_the_tibia_about_their_holes() {
        let Shapes(shapes) = shapes_of(&plateau());
        assert_eq!(shapes.len(), 4);
        for meniscus in MENISCI {
            let s = &shapes[&meniscus];
            // A tube about a circle: the centroid is the circle's centre, its nearest
            // vertex on the tube's inner equator, `big - small` from it.
            let inner = if meniscus == Tissue::MedialMeniscus {
                9.0
            } else {
                8.0
            };
            assert!((s.hole_mm - inner).abs() < 1e-9, "{meniscus}: {s:?}");
            assert!(s.hollowness > 0.6, "{meniscus}: {s:?}");
        }
        for cartilage in PLATES {
            let s = &shapes[&cartilage];
            assert!(s.hollowness < 0.25, "{cartilage}: {s:?}");
            for meniscus in MENISCI {
                assert!(shapes[&meniscus].tibia_mm > s.tibia_mm + 1.0, "{shapes:?}");
            }
        }
        assert!(contradictions(&Shapes(shapes)).is_empty());
    }

    #[test]
    fn a_meniscus_and_a_cartilage_swapped_are_named_as_a_pair() {
        let mut meshes = plateau();
        let meniscus = meshes.remove(&Tissue::MedialMeniscus).unwrap();
        let cartilage = meshes
            .insert(Tissue::MedialTibialCartilage, meniscus)
            .unwrap();
        meshes.insert(Tissue::MedialMeniscus, cartilage);
        let shapes = shapes_of(&meshes);
        let found = contradictions(&shapes);
        assert!(
            found.contains(&Contradiction {
                meniscus: Tissue::MedialMeniscus,
                cartilage: Tissue::MedialTibialCartilage
            }),
            "{found:?}"
        );
        assert_eq!(
            suspected_swaps(&shapes, &found),
            [[(Tissue::MedialTibialCartilage, Tissue::MedialMeniscus)]]
        );
    }

    #[test]
    fn both_menisci_swapped_with_the_plates_are_named_together() {
        let mut meshes = plateau();
        for (meniscus, cartilage) in MENISCI.iter().zip(&PLATES) {
            let ring = meshes.remove(meniscus).unwrap();
            let plate = meshes.insert(*cartilage, ring).unwrap();
            meshes.insert(*meniscus, plate);
        }
        let shapes = shapes_of(&meshes);
        let found = contradictions(&shapes);
        assert_eq!(found.len(), 4, "{found:?}");
        // The shapes say which are rings, not which side each lies on.
        use Tissue::*;
        assert_eq!(
            suspected_swaps(&shapes, &found),
            [
                [
                    (MedialTibialCartilage, MedialMeniscus),
                    (LateralTibialCartilage, LateralMeniscus)
                ],
                [
                    (MedialTibialCartilage, LateralMeniscus),
                    (LateralTibialCartilage, MedialMeniscus)
                ]
            ]
        );
    }

    #[test]
    fn a_flat_meniscus_is_still_one_by_its_hole() {
        let mut meshes = plateau();
        meshes.insert(
            Tissue::MedialMeniscus,
            ring(Point3::new(-20.0, 0.0, 0.5), 12.0, 0.5),
        );
        let shapes = shapes_of(&meshes);
        let Shapes(s) = &shapes;
        assert!(
            s[&Tissue::MedialMeniscus].tibia_mm < s[&Tissue::MedialTibialCartilage].tibia_mm,
            "{s:?}"
        );
        assert!(contradictions(&shapes).is_empty());
    }

    #[test]
    fn without_a_tibia_or_a_tissue_nothing_is_compared() {
        let mut meshes = plateau();
        meshes.remove(&Tissue::LateralTibialCartilage);
        let shapes = shapes_of(&meshes);
        assert_eq!(shapes.0.len(), 3);
        assert!(contradictions(&shapes).is_empty());
        meshes.remove(&Tissue::Tibia);
        assert!(shapes_of(&meshes).0.is_empty());
    }

    /// lenhart2015's shapes (smoothed meshes, 2026-12-24) with the lateral meniscus's and
    /// lateral tibial cartilage's labels swapped: the medial meniscus is then nearer the tibia
    /// and less hollow than the ring under the lateral plate's label, which the swap explains
    /// without the medial meniscus.
    #[test]
    fn a_swap_explains_only_the_contradictions_of_the_meniscus_it_relabels() {
        use Tissue::*;
        let shape = |tibia_mm: f64, hollowness: f64| Shape {
            tibia_mm,
            hole_mm: hollowness * 10.0,
            radius_mm: 10.0,
            hollowness,
        };
        let shapes = Shapes(BTreeMap::from([
            (MedialMeniscus, shape(3.04, 0.30)),
            (LateralMeniscus, shape(0.32, 0.16)),
            (MedialTibialCartilage, shape(0.28, 0.01)),
            (LateralTibialCartilage, shape(3.61, 0.38)),
        ]));
        let found = contradictions(&shapes);
        let pair = |meniscus, cartilage| Contradiction {
            meniscus,
            cartilage,
        };
        assert_eq!(
            found,
            [
                pair(MedialMeniscus, LateralTibialCartilage),
                pair(LateralMeniscus, LateralTibialCartilage)
            ]
        );
        let swaps = suspected_swaps(&shapes, &found);
        assert_eq!(swaps, [[(LateralTibialCartilage, LateralMeniscus)]]);
        assert_eq!(
            explained(&found, &swaps),
            [pair(LateralMeniscus, LateralTibialCartilage)]
        );
        assert_eq!(explained(&found, &[]), found);
    }
}
