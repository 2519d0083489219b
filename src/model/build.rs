//! Assemble the [`KneeModel`] from the coords stage's FemCS meshes, wedges and insertions.
//!
//! Order: (1) each meniscus whose wedges penetrate its tibial cartilage by more than the limit
//! is moved proximally (along −TibCS X) until they do not; (2) bodies and their mass
//! properties; (3) the sMCL wrapping spheres; (4) fibres — ends checked against their
//! surfaces, meniscal ends bound to the nearest wedge, l_e measured, Table 1's properties and
//! the toe splines; (5) springs, wedge joints, contact pairs with their initial state; (6)
//! joints and loads, their signs taken from the Grood–Suntay convention so that "flexion",
//! "varus" and "internal" mean the same on both sides.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use super::checks::{self, Bone};
use super::ligaments::FibreEnds;
use super::options::{toe_source, ModelOptions, ToeShape};
use super::wrapping::place_sphere;
use super::*;
use crate::cut::Wedges;
use crate::frames::grood_suntay::coordinates;
use crate::mechanics::contact::ContactSurface;
use crate::mesh::adjacency::vertex_normals;
use crate::mesh::distance::DistanceField;
use crate::mesh::mass::{mass_properties, MassProperties};
use crate::mesh::shapes::icosphere;

/// Density of the meniscus wedges (kg/m³): the protocol's near-massless 1e-5.
pub const WEDGE_DENSITY_KG_PER_M3: f64 = 1e-5;

/// What the model is built from, all in FemCS at extension (mm).
pub struct ModelInput<'a> {
    pub specimen: &'a str,
    pub side: Side,
    /// Every smoothed mesh by tissue name, and the split cartilage pieces by their names
    /// (`medial_femoral_cartilage`, …).
    pub parts: &'a BTreeMap<String, TriMesh>,
    /// The wedges of each meniscus, by tissue name.
    pub menisci: &'a BTreeMap<&'static str, Wedges>,
    /// The 45 fibres with their ends in FemCS.
    pub fibres: &'a [FibreEnds],
    pub femcs_from_tibcs: Isometry3<f64>,
    /// Directory of the part files, relative to the run directory (`model`).
    pub part_dir: &'a str,
}

/// Why a model could not be built. Each names the fibre, body or part and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("[model] {0}")]
    Options(String),
    #[error("the model needs the {part} mesh ({needed_for}); add it to [input]")]
    MissingPart { part: String, needed_for: String },
    #[error("{fiber}: its {body} insertion lies {distance_mm:.2} mm from the {surface} surface, expected within {limit_mm} mm ([model] max_insertion_distance_mm)")]
    InsertionOffSurface {
        fiber: String,
        body: String,
        surface: String,
        distance_mm: f64,
        limit_mm: f64,
    },
    #[error("{fiber}: its {meniscus} attachment is {distance_mm:.2} mm from the nearest wedge, expected on a wedge (within {limit_mm} mm)")]
    NotOnWedge {
        fiber: String,
        meniscus: String,
        distance_mm: f64,
        limit_mm: f64,
    },
    #[error("{proximal} and {distal} meet at the sMCL wrapping sphere, but {proximal}'s tibial end is {distance_mm:.2} mm from {distal}'s nearest end, expected within 1 mm")]
    SmclJunction {
        proximal: String,
        distal: String,
        distance_mm: f64,
    },
    #[error("{fiber}: {message}")]
    Fibre { fiber: String, message: String },
}

fn missing(part: &str, needed_for: &str) -> ModelError {
    ModelError::MissingPart {
        part: part.into(),
        needed_for: needed_for.into(),
    }
}

/// Combined mass properties of several parts.
fn combine(parts: &[MassProperties]) -> MassProperties {
    let mass: f64 = parts.iter().map(|p| p.mass_kg).sum();
    let volume: f64 = parts.iter().map(|p| p.volume_mm3).sum();
    let centre = if mass > 0.0 {
        parts.iter().fold(Vector3::zeros(), |a, p| {
            a + Vector3::from(p.centre_of_mass_mm) * p.mass_kg
        }) / mass
    } else {
        Vector3::zeros()
    };
    let inertia = parts.iter().fold(Matrix3::zeros(), |acc, p| {
        let d = Vector3::from(p.centre_of_mass_mm) - centre;
        let own = Matrix3::from_fn(|r, c| p.inertia_kg_mm2[r][c]);
        acc + own + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * p.mass_kg
    });
    MassProperties {
        volume_mm3: volume,
        mass_kg: mass,
        centre_of_mass_mm: centre.into(),
        inertia_kg_mm2: std::array::from_fn(|r| std::array::from_fn(|c| inertia[(r, c)])),
    }
}

/// The parts of a body and their densities.
struct BodyParts {
    name: String,
    kind: BodyKind,
    motion: Motion,
    parts: Vec<(String, f64)>,
}

fn wedge_name(meniscus: &str, number: usize) -> String {
    format!("{meniscus}_wedge_{number:02}")
}

fn side_of(meniscus: &str) -> &'static str {
    if meniscus.starts_with("medial") {
        "medial"
    } else {
        "lateral"
    }
}

/// The calibration targets of SPEC section 6: group, its fibres' structure (and bundle), F^e.
const TARGETS: [(&str, &str, Option<&str>, f64); 10] = [
    ("ACL", "ACL", None, 37.0),
    ("sMCL_Prox", "sMCL_Prox", None, 4.0),
    ("sMCL_Dist", "sMCL_Dist", None, 4.0),
    ("LCL", "LCL", None, 20.0),
    ("FFL", "FFL", None, 1.0),
    ("OPL", "OPL", None, 10.0),
    ("POL", "POL", None, 18.0),
    ("MPC", "PMC", None, 1.0),
    ("LPC", "PLC", None, 4.0),
    ("PCL_PM", "PCL", Some("PM"), 10.0),
];

/// A fibre's rule: fixed where `[model.fixed_slack_length_mm]` gives its l₀, else the
/// protocol's ([`protocol_slack_rule`]).
fn slack_rule(spec: &super::ligaments::FibreSpec, options: &ModelOptions) -> SlackRule {
    if options.fixed_slack_length_mm.contains_key(spec.name) {
        SlackRule::Fixed
    } else {
        protocol_slack_rule(spec)
    }
}

/// A calibration group's target is the resultant of all its fibres, so a group is fixed
/// whole or not at all; the message names the group and the fibres left out.
fn check_fixed_groups(options: &ModelOptions) -> Result<(), ModelError> {
    for (group, ..) in TARGETS {
        let members: Vec<&str> = super::ligaments::FIBRES
            .iter()
            .filter(|s| {
                matches!(protocol_slack_rule(s), SlackRule::Calibrated { group: g } if g == group)
            })
            .map(|s| s.name)
            .collect();
        let (given, missing): (Vec<&str>, Vec<&str>) = members
            .into_iter()
            .partition(|name| options.fixed_slack_length_mm.contains_key(*name));
        if !given.is_empty() && !missing.is_empty() {
            return Err(ModelError::Options(format!(
                "fixed_slack_length_mm fixes {} of calibration group {group} but not {}: \
                 expected every fibre of the group or none",
                given.join(", "),
                missing.join(", ")
            )));
        }
    }
    Ok(())
}

fn protocol_slack_rule(spec: &super::ligaments::FibreSpec) -> SlackRule {
    if spec.bodies[0].ends_with("meniscus") {
        return SlackRule::AtExtension;
    }
    if spec.structure == "ALL" {
        return SlackRule::PercentOfExtension { percent: 115.0 };
    }
    if spec.structure == "PCL" && spec.bundle == Some("AL") {
        return SlackRule::PercentOfExtension { percent: 110.0 };
    }
    let group = TARGETS
        .iter()
        .find(|(_, s, b, _)| *s == spec.structure && (b.is_none() || *b == spec.bundle))
        .map(|(g, ..)| g.to_string())
        .expect("every non-meniscal fibre outside ALL and PCL AL has a calibration group");
    SlackRule::Calibrated { group }
}

/// Build the model. Returns it with its geometry (parts in FemCS, menisci as shifted).
pub fn build(
    input: &ModelInput,
    options: &ModelOptions,
) -> Result<(KneeModel, ModelGeometry), ModelError> {
    options
        .validate()
        .map_err(|m| ModelError::Options(m.trim_start_matches("[model] ").to_string()))?;
    check_fixed_groups(options)?;
    let part = |name: &str, needed_for: &str| {
        input
            .parts
            .get(name)
            .filter(|m| !m.triangles.is_empty())
            .ok_or_else(|| missing(name, needed_for))
    };
    let femcs_from_tibcs = input.femcs_from_tibcs;
    let tibial_x = femcs_from_tibcs.rotation * Vector3::x();
    let proximal = -tibial_x;
    let mut geometry = ModelGeometry::default();
    let mut warnings = vec![];
    let cartilage_pieces = [
        "medial_femoral_cartilage",
        "lateral_femoral_cartilage",
        "medial_tibial_cartilage",
        "lateral_tibial_cartilage",
    ];
    for name in ["femur", "tibia"].into_iter().chain(cartilage_pieces) {
        geometry.parts.insert(
            name.into(),
            part(name, "contact and the bone bodies")?.clone(),
        );
    }
    if let Some(fibula) = input.parts.get("fibula") {
        geometry.parts.insert("fibula".into(), fibula.clone());
    }

    // (1) Meniscus wedges, moved proximally where they penetrate the tibial cartilage.
    let contact = &options.contact;
    let params = |k: f64| ContactParams {
        stiffness: k,
        exponent: contact.exponent,
        max_damping_n_s_per_mm: contact.damping_n_s_per_mm,
        damping_depth_mm: contact.damping_depth_mm,
        search_mm: contact.search_mm,
    };
    // Built once: the lift below and the contact pairs' initial state both use them.
    let mut surfaces: BTreeMap<String, ContactSurface> = geometry
        .parts
        .par_iter()
        .filter_map(|(n, m)| ContactSurface::new(m.clone()).map(|s| (n.clone(), s)))
        .collect();
    let mut shifts = vec![];
    let mut wedge_meshes: BTreeMap<String, (String, usize, TriMesh)> = BTreeMap::new();
    for meniscus in ["medial_meniscus", "lateral_meniscus"] {
        let wedges = input
            .menisci
            .get(meniscus)
            .ok_or_else(|| missing(meniscus, "its wedges and attachments"))?;
        let cartilage = &surfaces[&format!("{}_tibial_cartilage", side_of(meniscus))];
        let wedge_surfaces: Vec<ContactSurface> = wedges
            .wedges
            .par_iter()
            .filter_map(|w| ContactSurface::new(w.mesh.clone()))
            .collect();
        let depth_of = |shift: Vector3<f64>| {
            wedge_surfaces
                .iter()
                .map(|s| checks::initial_contact(s, cartilage, &params(1.0), shift).0)
                .fold(0.0, f64::max)
        };
        let before = depth_of(Vector3::zeros());
        let limit = options.meniscus_penetration_limit_mm;
        let mut shift = Vector3::zeros();
        let mut depth = before;
        // Each step lifts by the excess (plus 0.01 mm); curved contact can need a few.
        for _ in 0..40 {
            if depth <= limit {
                break;
            }
            shift += proximal * (depth - limit + 0.01);
            depth = depth_of(shift);
        }
        if depth > limit {
            return Err(ModelError::Options(format!(
                "{meniscus}: could not lift it out of the tibial cartilage below {limit} mm (still {depth:.2} mm after {:.1} mm)",
                shift.norm()
            )));
        }
        if shift.norm() > 0.0 {
            shifts.push(MeniscusShift {
                meniscus: meniscus.into(),
                depth_before_mm: before,
                depth_after_mm: depth,
                shift_mm: shift.into(),
            });
        }
        for w in &wedges.wedges {
            let mut m = w.mesh.clone();
            m.map_vertices(|p| p + shift);
            wedge_meshes.insert(
                wedge_name(meniscus, w.number),
                (meniscus.into(), w.number, m),
            );
        }
    }
    let shift_of = |meniscus: &str| {
        shifts
            .iter()
            .find(|s| s.meniscus == meniscus)
            .map_or(Vector3::zeros(), |s| Vector3::from(s.shift_mm))
    };

    // (2) Bodies.
    let mut body_parts = vec![
        BodyParts {
            name: "femur".into(),
            kind: BodyKind::Femur,
            motion: Motion::PrescribedFlexion,
            parts: vec![
                ("femur".into(), 1600.0),
                ("medial_femoral_cartilage".into(), 1000.0),
                ("lateral_femoral_cartilage".into(), 1000.0),
            ],
        },
        BodyParts {
            name: "tibia".into(),
            kind: BodyKind::Tibia,
            motion: Motion::FlexionLocked,
            parts: std::iter::once(("tibia".to_string(), 1600.0))
                .chain(
                    geometry
                        .parts
                        .contains_key("fibula")
                        .then(|| ("fibula".into(), 1600.0)),
                )
                .chain([
                    ("medial_tibial_cartilage".into(), 1000.0),
                    ("lateral_tibial_cartilage".into(), 1000.0),
                ])
                .collect(),
        },
    ];
    for (name, (meniscus, number, mesh)) in &wedge_meshes {
        geometry.parts.insert(name.clone(), mesh.clone());
        body_parts.push(BodyParts {
            name: name.clone(),
            kind: BodyKind::MeniscusWedge {
                meniscus: meniscus.clone(),
                number: *number,
            },
            motion: Motion::Free,
            parts: vec![(name.clone(), WEDGE_DENSITY_KG_PER_M3)],
        });
    }

    // (3) sMCL wrapping spheres at the proximal sMCL fibres' tibial ends.
    let tibia_mesh = &geometry.parts["tibia"].clone();
    let tibia_field = surfaces
        .get("tibia")
        .map(ContactSurface::distance_field)
        .ok_or_else(|| missing("tibia", "wrapping"))?;
    let tibia_normals = vertex_normals(tibia_mesh);
    let radius = options.smcl_sphere_diameter_mm / 2.0;
    let find_fibre = |name: &str| input.fibres.iter().find(|f| f.spec.name == name);
    let mut spheres: BTreeMap<&str, (Point3<f64>, Vector3<f64>)> = BTreeMap::new();
    let mut smcl_distal_junction_end: BTreeMap<String, usize> = BTreeMap::new();
    let wraps_smcl = !(options.is_resected("sMCL_Prox") && options.is_resected("sMCL_Dist"));
    let wrapped_labels: &[&str] = if wraps_smcl { &["A", "C", "P"] } else { &[] };
    for &label in wrapped_labels {
        let (prox_name, dist_name) = (format!("sMCL_Prox_{label}"), format!("sMCL_Dist_{label}"));
        let (Some(prox), Some(dist)) = (find_fibre(&prox_name), find_fibre(&dist_name)) else {
            return Err(ModelError::Fibre {
                fiber: prox_name,
                message: "the sMCL fibres are missing from the insertions".into(),
            });
        };
        let junction = prox.ends[1].point_mm;
        let (nearest, gap) = [0, 1]
            .map(|i| (i, (dist.ends[i].point_mm - junction).norm()))
            .into_iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("two ends");
        if gap > 1.0 {
            return Err(ModelError::SmclJunction {
                proximal: prox_name,
                distal: dist_name,
                distance_mm: gap,
            });
        }
        smcl_distal_junction_end.insert(dist_name, nearest);
        let placed = place_sphere(tibia_mesh, &tibia_field, &tibia_normals, &junction, radius)
            .ok_or_else(|| ModelError::Fibre {
                fiber: prox_name.clone(),
                message: "no tibial surface normal near the wrapping sphere".into(),
            })?;
        let name = format!("smcl_sphere_{label}");
        geometry
            .parts
            .insert(name.clone(), icosphere(placed.centre_mm, radius, 2));
        spheres.insert(label, (placed.centre_mm, placed.normal));
        body_parts.push(BodyParts {
            name: name.clone(),
            kind: BodyKind::SmclSphere {
                label: label.into(),
                radius_mm: radius,
            },
            motion: Motion::Planar {
                on: "tibia".into(),
                normal: placed.normal.into(),
            },
            parts: vec![],
        });
    }

    let mut bodies = vec![];
    for b in body_parts {
        let props: Vec<MassProperties> = b
            .parts
            .iter()
            .map(|(p, density)| mass_properties(&geometry.parts[p], *density))
            .collect();
        let mut total = combine(&props);
        if let BodyKind::SmclSphere { .. } = b.kind {
            let (centre, _) = spheres[&b.name["smcl_sphere_".len()..]];
            let i = 0.4 * options.smcl_sphere_mass_kg * radius * radius;
            total = MassProperties {
                volume_mm3: 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3),
                mass_kg: options.smcl_sphere_mass_kg,
                centre_of_mass_mm: arr(&centre),
                inertia_kg_mm2: [[i, 0.0, 0.0], [0.0, i, 0.0], [0.0, 0.0, i]],
            };
        }
        let part_records = b
            .parts
            .iter()
            .zip(&props)
            .map(|((p, density), m)| Part {
                name: p.clone(),
                file: format!("{}/{p}.stl", input.part_dir),
                density_kg_per_m3: *density,
                volume_mm3: m.volume_mm3,
                triangles: geometry.parts[p].triangles.len(),
            })
            .chain(if let BodyKind::SmclSphere { .. } = b.kind {
                Some(Part {
                    name: b.name.clone(),
                    file: format!("{}/{}.stl", input.part_dir, b.name),
                    density_kg_per_m3: options.smcl_sphere_mass_kg / (total.volume_mm3 * 1e-9),
                    volume_mm3: total.volume_mm3,
                    triangles: geometry.parts[&b.name].triangles.len(),
                })
            } else {
                None
            })
            .collect();
        bodies.push(Body {
            name: b.name,
            kind: b.kind,
            parts: part_records,
            mass_kg: total.mass_kg,
            centre_of_mass_mm: total.centre_of_mass_mm,
            inertia_kg_mm2: total.inertia_kg_mm2,
            motion: b.motion,
        });
    }

    // (4) Fibres.
    let fields: BTreeMap<String, DistanceField> = ["femur", "tibia", "fibula"]
        .into_iter()
        .chain(["medial_meniscus", "lateral_meniscus"])
        .filter_map(|n| {
            let field = if n.ends_with("meniscus") {
                let mut m = input.parts.get(n)?.clone();
                let s = shift_of(n);
                m.map_vertices(|p| p + s);
                DistanceField::new(&m)
            } else {
                surfaces.get(n).map(ContactSurface::distance_field)
            };
            field.map(|f| (n.to_string(), f))
        })
        .collect();
    // The wedges as they are placed: fields for the fibres now, contact surfaces below.
    let wedge_surfaces: BTreeMap<String, ContactSurface> = wedge_meshes
        .par_iter()
        .filter_map(|(n, (_, _, m))| ContactSurface::new(m.clone()).map(|s| (n.clone(), s)))
        .collect();
    let wedge_fields: BTreeMap<&String, DistanceField> = wedge_surfaces
        .iter()
        .map(|(n, s)| (n, s.distance_field()))
        .collect();
    let limit = options.max_insertion_distance_mm;
    let stiffness = |name: &str, structure: &str, catalogue: f64| {
        options
            .stiffness_n_per_mm
            .get(name)
            .or_else(|| options.stiffness_n_per_mm.get(structure))
            .map_or((catalogue, Source::Protocol), |k| (*k, Source::Pipeline))
    };
    let source_stiffness = |source: &str| {
        let catalogue = super::ligaments::FIBRES
            .iter()
            .find(|f| f.structure == source || f.structure == format!("{source}_Prox"))
            .map_or(0.0, |f| f.stiffness_n_per_mm);
        stiffness("", source, catalogue).0
    };
    let bones: Vec<(&str, &str)> = [("femur", "femur"), ("tibia", "tibia"), ("fibula", "tibia")]
        .into_iter()
        .filter(|(n, _)| fields.contains_key(*n))
        .collect();
    let bone_list: Vec<Bone> = bones
        .iter()
        .map(|(n, b)| Bone {
            name: n,
            body: b,
            field: &fields[*n],
        })
        .collect();
    let mut fibres = vec![];
    let mut unchecked_on_fibula = vec![];
    for f in input
        .fibres
        .iter()
        .filter(|f| !options.is_resected(f.spec.structure))
    {
        let spec = &f.spec;
        let mut ends = vec![];
        for (i, end) in f.ends.iter().enumerate() {
            let tissue = end.body.as_str();
            let mut point = end.point_mm;
            if tissue.ends_with("meniscus") {
                point += shift_of(tissue);
            }
            // The fibula is optional (SPEC §0) and rigid with the tibia: without its mesh, an
            // end on it is taken as given, on the tibia's body, with nothing to check it on.
            if tissue == "fibula" && !fields.contains_key(tissue) {
                unchecked_on_fibula.push(spec.name);
                ends.push(Attachment {
                    body: "tibia".into(),
                    point_mm: arr(&point),
                    surface: None,
                    surface_distance_mm: None,
                });
                continue;
            }
            let field = fields
                .get(tissue)
                .ok_or_else(|| missing(tissue, spec.name))?;
            let probe = TriMesh {
                vertices: vec![point],
                triangles: vec![],
            };
            let distance = field.distances(&probe)[0];
            if distance > limit {
                return Err(ModelError::InsertionOffSurface {
                    fiber: spec.name.into(),
                    body: tissue.into(),
                    surface: tissue.into(),
                    distance_mm: distance,
                    limit_mm: limit,
                });
            }
            let body = match tissue {
                "femur" => "femur".to_string(),
                "tibia" | "fibula" => "tibia".to_string(),
                meniscus => {
                    let (wedge, d) = wedge_fields
                        .iter()
                        .filter(|(n, _)| n.starts_with(meniscus))
                        .map(|(n, field)| ((*n).clone(), field.distances(&probe)[0]))
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .ok_or_else(|| missing(meniscus, spec.name))?;
                    if d > limit {
                        return Err(ModelError::NotOnWedge {
                            fiber: spec.name.into(),
                            meniscus: meniscus.into(),
                            distance_mm: d,
                            limit_mm: limit,
                        });
                    }
                    wedge
                }
            };
            // The sMCL's two parts meet at their sphere.
            let label = spec.name.rsplit('_').next().unwrap_or("");
            let at_sphere = (spec.structure == "sMCL_Prox" && i == 1)
                || (spec.structure == "sMCL_Dist"
                    && smcl_distal_junction_end.get(spec.name) == Some(&i));
            let (body, point) = if at_sphere {
                (format!("smcl_sphere_{label}"), spheres[label].0)
            } else {
                (body, point)
            };
            ends.push(Attachment {
                body,
                point_mm: arr(&point),
                surface: Some(tissue.to_string()),
                surface_distance_mm: Some(distance),
            });
        }
        let ends: [Attachment; 2] = ends.try_into().expect("two ends");
        let (a, b) = (
            Point3::from(ends[0].point_mm),
            Point3::from(ends[1].point_mm),
        );
        let length = (b - a).norm();
        if length.is_nan() || length <= 0.1 {
            return Err(ModelError::Fibre {
                fiber: spec.name.into(),
                message: format!(
                    "its ends are {length:.3} mm apart, expected a fibre longer than 0.1 mm"
                ),
            });
        }
        let (k, k_source) = stiffness(spec.name, spec.structure, spec.stiffness_n_per_mm);
        let (toe_elongation, toe) = match (spec.law, toe_source(spec.structure)) {
            (FibreLaw::Linear, _) | (_, None) => (0.0, None),
            (_, Some(source)) => {
                let dt = options.toe_strain * length;
                let default = ToeShape::blankevoort1991();
                let shape = options.toe.get(source).unwrap_or(&default);
                let scale_k = if spec.law == FibreLaw::ToeOnly {
                    source_stiffness(source)
                } else {
                    k
                };
                let spline = Akima::new(
                    shape.elongation_fraction.iter().map(|e| e * dt).collect(),
                    shape
                        .force_fraction
                        .iter()
                        .map(|f| f * scale_k * dt)
                        .collect(),
                )
                .map_err(|e| ModelError::Fibre {
                    fiber: spec.name.into(),
                    message: format!("toe spline: {e}"),
                })?;
                (
                    dt,
                    Some(ToeCurve {
                        shape_of: source.into(),
                        shape_source: if *shape == default {
                            Source::Protocol
                        } else {
                            Source::Pipeline
                        },
                        spline,
                    }),
                )
            }
        };
        let rule = slack_rule(spec, options);
        let slack = match &rule {
            SlackRule::PercentOfExtension { percent } => length * percent / 100.0,
            SlackRule::Fixed => options.fixed_slack_length_mm[spec.name],
            _ => length,
        };
        let (deepest, bone) = checks::deepest_in_bone(
            &a,
            &b,
            [
                checks::bone_body(&ends[0].body),
                checks::bone_body(&ends[1].body),
            ],
            &bone_list,
            options.insertion_skip_mm(),
        );
        if deepest > options.through_bone_tolerance_mm {
            warnings.push(format!(
                "{}: its straight line passes {deepest:.2} mm deep through the {} at full extension",
                spec.name,
                bone.as_deref().unwrap_or("bone")
            ));
        }
        fibres.push(FibreElement {
            name: spec.name.into(),
            structure: spec.structure.into(),
            bundle: spec.bundle.map(str::to_string),
            law: spec.law,
            stiffness_n_per_mm: k,
            stiffness_source: k_source,
            fibre_count: spec.fibre_count,
            damping_n_s_per_mm: options.fibre_damping_n_s_per_mm,
            toe_elongation_mm: toe_elongation,
            toe,
            length_at_extension_mm: length,
            slack_length_mm: slack,
            slack_rule: rule,
            capsule: matches!(spec.structure, "PMC" | "PLC"),
            ends,
            deepest_in_bone_mm: deepest,
            deepest_in_bone: bone,
        });
    }

    if !unchecked_on_fibula.is_empty() {
        warnings.push(format!(
            "no fibula mesh: the fibula ends of {} are taken as given, on the tibia's body, \
             unchecked against a surface",
            unchecked_on_fibula.join(", ")
        ));
    }

    // (5) Springs of the wrapping.
    let k_sphere = options.smcl_sphere_spring_n_per_mm;
    let sphere_end = |label: &str| Attachment {
        body: format!("smcl_sphere_{label}"),
        point_mm: arr(&spheres[label].0),
        surface: None,
        surface_distance_mm: None,
    };
    let mut springs = vec![];
    for &label in wrapped_labels {
        springs.push(SpringElement {
            name: format!("smcl_sphere_{label}_to_tibia"),
            stiffness_n_per_mm: k_sphere,
            damping_n_s_per_mm: options.fibre_damping_n_s_per_mm,
            rest_length_mm: 0.0,
            ends: [
                sphere_end(label),
                Attachment {
                    body: "tibia".into(),
                    ..sphere_end(label)
                },
            ],
        });
    }
    for pair in wrapped_labels.windows(2) {
        let (x, y) = (pair[0], pair[1]);
        springs.push(SpringElement {
            name: format!("smcl_spheres_{x}_{y}"),
            stiffness_n_per_mm: k_sphere,
            damping_n_s_per_mm: options.fibre_damping_n_s_per_mm,
            rest_length_mm: (spheres[x].0 - spheres[y].0).norm(),
            ends: [sphere_end(x), sphere_end(y)],
        });
    }

    // Wedge joints.
    let mut wedge_joints = vec![];
    for (meniscus, wedges) in input.menisci.iter() {
        let shift = shift_of(meniscus);
        for j in &wedges.joints {
            let [i, k] = j.between;
            wedge_joints.push(WedgeJointElement {
                name: format!("{meniscus}_joint_{i:02}_{k:02}"),
                i: wedge_name(meniscus, i),
                j: wedge_name(meniscus, k),
                origin_mm: (Vector3::from(j.origin_mm) + shift).into(),
                circumferential: j.circumferential,
                radial: j.radial,
                axial: j.axial,
                stiffness: WedgeStiffness::default(),
                damping_s: 0.0,
            });
        }
    }

    // Contact pairs.
    let params_source = if options.contact == super::options::ContactOptions::default() {
        Source::Protocol
    } else {
        Source::Pipeline
    };
    let mut contacts = vec![];
    let pair = |name: String,
                kind: ContactKind,
                side: Option<&str>,
                a: (&str, &str),
                b: (&str, &str),
                k: f64| ContactPair {
        name,
        kind,
        side: side.map(str::to_string),
        a: PartRef {
            body: a.0.into(),
            part: a.1.into(),
        },
        b: PartRef {
            body: b.0.into(),
            part: b.1.into(),
        },
        params: params(k),
        params_source,
        initial: InitialContact {
            max_depth_mm: 0.0,
            force_n: 0.0,
            flagged: false,
        },
    };
    let (kc, km) = (contact.cartilage_stiffness, contact.meniscus_stiffness);
    for side in ["medial", "lateral"] {
        contacts.push(pair(
            format!("{side}_tibiofemoral"),
            ContactKind::Tibiofemoral,
            Some(side),
            ("femur", &format!("{side}_femoral_cartilage")),
            ("tibia", &format!("{side}_tibial_cartilage")),
            kc,
        ));
    }
    for name in wedge_meshes.keys() {
        let side = side_of(name);
        for (kind, body, part) in [
            (
                ContactKind::MeniscusFemoralCartilage,
                "femur",
                format!("{side}_femoral_cartilage"),
            ),
            (
                ContactKind::MeniscusTibialCartilage,
                "tibia",
                format!("{side}_tibial_cartilage"),
            ),
            (ContactKind::MeniscusFemur, "femur", "femur".to_string()),
        ] {
            contacts.push(pair(
                format!("{name}_{part}"),
                kind,
                Some(side),
                (name, name),
                (body, &part),
                km,
            ));
        }
    }
    contacts.push(pair(
        "bone_guard".into(),
        ContactKind::BoneGuard,
        None,
        ("femur", "femur"),
        ("tibia", "tibia"),
        kc,
    ));
    surfaces.extend(wedge_surfaces);
    for c in &mut contacts {
        let (depth, force) = checks::initial_contact(
            &surfaces[&c.a.part],
            &surfaces[&c.b.part],
            &c.params,
            Vector3::zeros(),
        );
        c.initial = InitialContact {
            max_depth_mm: depth,
            force_n: force,
            flagged: force > options.initial_force_limit_n,
        };
    }

    // (6) Joints and loads, signs from the Grood–Suntay convention.
    let small = 0.01;
    let gs = |femur: Isometry3<f64>, tibia: Isometry3<f64>| {
        coordinates(&femur, &(tibia * femcs_from_tibcs), input.side)
    };
    let rest = Isometry3::identity();
    let base = gs(rest, rest);
    let turn = |axis: Vector3<f64>| {
        Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_scaled_axis(axis * small),
        )
    };
    let flexion_sign = (gs(turn(Vector3::y()), rest).flexion_rad - base.flexion_rad).signum();
    let varus_sign = (gs(rest, turn(Vector3::z())).varus_rad - base.varus_rad).signum();
    let internal_sign = (gs(rest, turn(tibial_x)).internal_rad - base.internal_rad).signum();
    let tibial_z = femcs_from_tibcs.rotation * Vector3::z();
    let moved = Isometry3::from_parts(
        Translation3::from(tibial_z * small),
        UnitQuaternion::identity(),
    );
    let anterior_sign = (gs(rest, moved).anterior_mm - base.anterior_mm).signum();
    let joints = Joints {
        flexion_axis: (Vector3::y() * flexion_sign).into(),
        flexion_axis_point_mm: [0.0; 3],
        femcs_from_tibcs: rows_from_isometry(&femcs_from_tibcs),
    };
    let l = &options.loads;
    let loads = Loads {
        compression_n: l.compression_n,
        compression_direction: proximal.into(),
        anterior_n: l.anterior_n,
        anterior_direction: (tibial_z * anterior_sign).into(),
        varus_n_mm: l.varus_n_mm,
        varus_axis: (Vector3::z() * varus_sign).into(),
        internal_n_mm: l.internal_n_mm,
        internal_axis: (tibial_x * internal_sign).into(),
        point_mm: femcs_from_tibcs.translation.vector.into(),
        source: if *l == super::options::LoadOptions::default() {
            Source::Protocol
        } else {
            Source::Pipeline
        },
    };

    let calibration_groups = TARGETS
        .iter()
        .map(|(group, _, _, target)| CalibrationGroup {
            name: group.to_string(),
            fibres: fibres
                .iter()
                .filter(
                    |f| matches!(&f.slack_rule, SlackRule::Calibrated { group: g } if g == group),
                )
                .map(|f| f.name.clone())
                .collect(),
            target_n: *target,
        })
        .filter(|g| !g.fibres.is_empty())
        .collect();
    let units = super::validate::UNITS
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Ok((
        KneeModel {
            kneeprep_version: env!("CARGO_PKG_VERSION").into(),
            specimen: input.specimen.into(),
            side: input.side,
            units,
            bodies,
            fibres,
            springs,
            wedge_joints,
            contacts,
            joints,
            loads,
            calibration_groups,
            resected_structures: options.resected_structures.clone(),
            toe_strain: options.toe_strain,
            meniscus_shifts: shifts,
            warnings,
        },
        geometry,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::{cuboid, icosphere};

    #[test]
    fn combined_mass_properties_follow_the_parallel_axis_theorem() {
        // Two unit-density spheres 20 mm apart = one body: mass adds, centre midway, and the
        // inertia about the axis through both centres is twice one sphere's.
        let a = mass_properties(&icosphere(Point3::new(-10.0, 0.0, 0.0), 5.0, 4), 1000.0);
        let b = mass_properties(&icosphere(Point3::new(10.0, 0.0, 0.0), 5.0, 4), 1000.0);
        let both = combine(&[a, b]);
        assert!((both.mass_kg - 2.0 * a.mass_kg).abs() < 1e-12);
        assert!(Vector3::from(both.centre_of_mass_mm).norm() < 1e-9);
        assert!((both.inertia_kg_mm2[0][0] - 2.0 * a.inertia_kg_mm2[0][0]).abs() < 1e-9);
        let expected_yy = 2.0 * (a.inertia_kg_mm2[1][1] + a.mass_kg * 100.0);
        assert!((both.inertia_kg_mm2[1][1] - expected_yy).abs() < 1e-9 * expected_yy);
        let c = mass_properties(&cuboid(Point3::origin(), Point3::new(1.0, 2.0, 3.0)), 1.0);
        assert_eq!(combine(&[c]).mass_kg, c.mass_kg);
    }
}
