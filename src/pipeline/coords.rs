//! `kneeprep coords`: the mesh stages, then FemCS and TibCS, and everything in FemCS.
//! Landmarks come from `[input] landmarks`; those it lacks (or all, for `"auto"` or no file)
//! are found on the femur ([`crate::frames::landmarks`]), and `frames.json` lists which.
//!
//! Writes, besides the mesh stage's outputs:
//! - `frames.json`: origins and unit axes in scanner mm, `femur_from_scanner` and
//!   `tibia_from_scanner` (row-major 4×4: the protocol's SCN2FemCS and SCN2TibCS), the side,
//!   the diagnostics (femoral sections, every tibial slice's ellipse), each cartilage's and the
//!   fibula's distances to the bones (`placement`; one nearer another bone than its own stops
//!   the run), each meniscus's and tibial cartilage's distance to the tibia and hollowness
//!   (`meniscus_shapes`; a meniscus with a plate's on both stops the run), how the label map
//!   agrees with FemCS's lateral and anterior (`anatomy`; a disagreement stops the run), the
//!   knee's Grood–Suntay coordinates as imaged (`imaged_pose`) and `warnings` (a pose no knee is
//!   imaged in);
//! - `femcs/<tissue>.stl`: every smoothed mesh in FemCS; `femcs/landmarks.csv` and
//!   `femcs/insertions.csv` likewise;
//! - `femcs/{medial,lateral}_femoral_cartilage.stl` (and tibial, for a one-label tibial
//!   cartilage), `femcs/<meniscus>/wedge_NN.stl`, `cuts.json` (planes, axes, every wedge's
//!   span, volume, centroid and neighbours) and `qc/meniscus_wedges.png` (stage 4);
//! - `ligaments.json` (with `[input] insertions`): the 45 fibres checked against the
//!   protocol's catalogue, with their properties, ends in FemCS, lengths in the scan's pose
//!   and each end's distance to its body's surface;
//! - `qc/tibial_ellipses.png`: left, each slice's major + minor axis against its depth, the
//!   most contoured slice marked; right, that slice's contour and fitted ellipse in TibCS, to
//!   scale, seen from above with anterior up.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Point3;
use rayon::prelude::*;
use serde::Serialize;

use crate::config::Pipeline;
use crate::cut;
use crate::error::{output, Error};
use crate::frames::anatomy;
use crate::frames::condyle_axis::{self, CondyleSpheres};
use crate::frames::femur::{femur_frame, FemurDiagnostics, FemurFrameError, FlexionAxis};
use crate::frames::imaged_pose::{self, imaged_pose, ImagedPose};
use crate::frames::landmark_names;
use crate::frames::landmarks::{self, FoundLandmarks, LandmarkError};
use crate::frames::menisci::{self, Shapes};
use crate::frames::placement::{self, Placement};
use crate::frames::tibia::{tibia_frame, TibiaDiagnostics};
use crate::frames::Frame;
use crate::io;
use crate::mesh::distance::DistanceField;
use crate::model::{insertion_sides, ligaments};
use crate::pipeline::segment_to_mesh::{self, MeshStage};
use crate::progress::Ui;
use crate::tissue::Tissue;

/// What the stage produced.
pub struct CoordsStage {
    pub meshes: MeshStage,
    pub femur: Frame,
    pub tibia: Frame,
    pub femur_diagnostics: FemurDiagnostics,
    pub tibia_diagnostics: TibiaDiagnostics,
    pub found_landmarks: FoundLandmarks,
    pub cuts: CutsJson,
    /// Given vs found, where both exist (mm).
    pub given_vs_found_mm: BTreeMap<String, f64>,
    /// Every smoothed mesh in FemCS by tissue name, and the split cartilage pieces by theirs.
    pub femcs_parts: BTreeMap<String, crate::mesh::TriMesh>,
    /// The 45 fibres with their ends in FemCS (with `[input] insertions`).
    pub fibres_femcs: Option<Vec<ligaments::FibreEnds>>,
}

#[derive(Serialize)]
struct FrameJson {
    origin_mm: [f64; 3],
    x: [f64; 3],
    y: [f64; 3],
    z: [f64; 3],
}

impl From<&Frame> for FrameJson {
    fn from(f: &Frame) -> Self {
        Self {
            origin_mm: f.origin.coords.into(),
            x: f.x.into(),
            y: f.y.into(),
            z: f.z.into(),
        }
    }
}

#[derive(Serialize)]
struct FramesJson<'a> {
    side: crate::config::Side,
    femur: FrameJson,
    tibia: FrameJson,
    femur_from_scanner: [[f64; 4]; 4],
    tibia_from_scanner: [[f64; 4]; 4],
    femur_diagnostics: &'a FemurDiagnostics,
    /// With `flexion_axis = "condyle_spheres"`, the spheres FemCS Y runs through.
    condyle_spheres: Option<CondyleSpheres>,
    tibia_diagnostics: &'a TibiaDiagnostics,
    landmarks: LandmarksJson<'a>,
    /// Each cartilage's and the fibula's median distance to each bone ([`placement`]).
    placement: Placement,
    /// Each meniscus's and tibial cartilage's distance to the tibia and hollowness
    /// ([`menisci`]).
    meniscus_shapes: Shapes,
    /// How the segmented anatomy agrees with FemCS's medial, lateral and anterior
    /// ([`anatomy`]).
    anatomy: anatomy::Agreement,
    /// The Grood–Suntay coordinates of the knee as imaged ([`imaged_pose`]).
    imaged_pose: ImagedPose,
    warnings: Vec<String>,
}

#[derive(Serialize)]
struct LandmarksJson<'a> {
    /// Every landmark the frames used (scanner mm).
    used: BTreeMap<String, [f64; 3]>,
    /// The file's other landmarks, which the frames do not read.
    not_read: &'a [String],
    /// For the automatic ones: "given" (from the file) or "found".
    sources: &'a BTreeMap<String, &'static str>,
    found: &'a FoundLandmarks,
    /// Where a file gave a landmark that was also found: how far apart they are.
    given_vs_found_mm: &'a BTreeMap<String, f64>,
    /// How far each given femoral landmark lies from the smoothed femur surface (mm).
    given_distance_to_femur_mm: &'a BTreeMap<String, f64>,
}

/// The given landmarks the frames do not read; a name that looks like a slip for one they
/// read is an error naming the file, since the one meant would be found instead of given.
fn landmarks_not_read(
    path: Option<&Path>,
    given: Option<&BTreeMap<String, Point3<f64>>>,
) -> Result<Vec<String>, Error> {
    let (Some(path), Some(given)) = (path, given) else {
        return Ok(vec![]);
    };
    let mut not_read = vec![];
    for name in given.keys() {
        if let Some(meant) = landmark_names::slip_for(name) {
            let message = if given.contains_key(meant) {
                format!(
                    "landmark {name:?} looks like {meant:?}, which the file gives too: expected \
                     one of the two"
                )
            } else {
                format!(
                    "landmark {name:?} is not one the frames read, expected {meant:?} (the \
                     names read are {}; with {meant} missing it would be found on the femur \
                     instead of given)",
                    landmark_names::READ.join(", ")
                )
            };
            return Err(Error::Points(io::points::PointsError {
                path: path.to_path_buf(),
                message,
            }));
        }
        if !landmark_names::READ.contains(&name.as_str()) {
            not_read.push(name.clone());
        }
    }
    Ok(not_read)
}

/// A cutting error that `[cut]`'s options caused, named with the pipeline file; any other as
/// it is.
fn cutting_error(pipeline_path: &Path) -> impl Fn(cut::CuttingError) -> Error + '_ {
    move |e| match e {
        e @ (cut::CuttingError::SplitOutside { .. } | cut::CuttingError::AxisOutside { .. }) => {
            input_error(pipeline_path.to_path_buf(), e.to_string())
        }
        other => other.into(),
    }
}

fn input_error(path: PathBuf, message: String) -> Error {
    Error::Config(crate::config::ConfigError { path, message })
}

/// "lateral_meniscus lies 45.0 mm medial of medial_meniscus, …": each pair's offset, medial
/// where it is negative.
fn lying(pairs: &[anatomy::LateralOffset]) -> String {
    let each: Vec<String> = pairs
        .iter()
        .map(|o| {
            let way = if o.offset_mm < 0.0 {
                "medial"
            } else {
                "lateral"
            };
            format!(
                "{} lies {:.1} mm {way} of {}",
                o.lateral.name(),
                o.offset_mm.abs(),
                o.medial.name()
            )
        })
        .collect();
    each.join(", ")
}

/// [`placement::check`], then [`placement::oversized`], then [`check_menisci`], of the
/// smoothed meshes: a tissue nearer another bone than its own, a cartilage not smaller than
/// its bone, or a meniscus with a tibial cartilage's shape and place, turned into an error
/// naming the labels that may be swapped in `[input]`.
fn check_placement(meshes: &MeshStage, pipeline_path: &Path) -> Result<(Placement, Shapes), Error> {
    let smoothed: BTreeMap<Tissue, &crate::mesh::TriMesh> = Tissue::ALL
        .iter()
        .filter_map(|t| Some((*t, meshes.smoothed_mesh(*t)?)))
        .collect();
    let misplaced = match placement::check(&smoothed) {
        Ok(placement) => {
            // Only once the distances agree: a cartilage given another's label may well be
            // larger than that one's bone.
            if let Some(o) = placement::oversized(&smoothed).first() {
                return Err(input_error(
                    pipeline_path.to_path_buf(),
                    format!(
                        "[input]: {} encloses {:.0} mm³, its bone {} {:.0} mm³; expected the \
                         bone the larger — are {} and {} swapped in [input]?",
                        o.cartilage, o.cartilage_mm3, o.bone, o.bone_mm3, o.bone, o.cartilage
                    ),
                ));
            }
            return Ok((placement, check_menisci(&smoothed, pipeline_path)?));
        }
        Err(misplaced) => misplaced,
    };
    let each: Vec<String> = misplaced
        .iter()
        .map(|m| {
            format!(
                "{} lies nearer the {} (median {:.1} mm) than the {} ({:.1} mm)",
                m.tissue, m.nearest, m.nearest_mm, m.own, m.own_mm
            )
        })
        .collect();
    let labels: Vec<&str> = misplaced.iter().map(|m| m.tissue.name()).collect();
    let swaps: Vec<Vec<(Tissue, Tissue)>> = placement::suspected_swaps(&smoothed, &misplaced)
        .into_iter()
        .map(|swap| vec![swap])
        .collect();
    let question = swap_question(
        &swaps,
        format!(
            "is the label of {} another tissue's?",
            labels.join(", and of ")
        ),
    );
    Err(input_error(
        pipeline_path.to_path_buf(),
        format!(
            "[input]: {}; expected each cartilage on its own bone and the fibula beside the \
             tibia — {question}",
            each.join(", ")
        ),
    ))
}

/// "are a and b, or c and d, swapped in [input]?" (each alternative one or more swaps made
/// together: "a and b, and c and d"), or `otherwise` without an alternative.
fn swap_question(alternatives: &[Vec<(Tissue, Tissue)>], otherwise: String) -> String {
    if alternatives.is_empty() {
        return otherwise;
    }
    let each: Vec<String> = alternatives
        .iter()
        .map(|swaps| {
            let pairs: Vec<String> = swaps.iter().map(|(a, b)| format!("{a} and {b}")).collect();
            pairs.join(", and ")
        })
        .collect();
    let comma = if each.len() > 1 || alternatives.iter().any(|s| s.len() > 1) {
        ","
    } else {
        ""
    };
    format!("are {}{comma} swapped in [input]?", each.join(", or "))
}

/// [`menisci::measure`] of the smoothed meshes, a [`menisci::contradictions`] turned into an
/// error naming the labels that may be swapped in `[input]` and the contradictions those swaps
/// explain ([`menisci::explained`]).
fn check_menisci(
    smoothed: &BTreeMap<Tissue, &crate::mesh::TriMesh>,
    pipeline_path: &Path,
) -> Result<Shapes, Error> {
    let shapes = menisci::measure(smoothed);
    let contradictions = menisci::contradictions(&shapes);
    if contradictions.is_empty() {
        return Ok(shapes);
    }
    let Shapes(each) = &shapes;
    let measured = |t: &Tissue| {
        let s = &each[t];
        format!("{t} ({:.2} mm, {:.2})", s.tibia_mm, s.hollowness)
    };
    let swaps = menisci::suspected_swaps(&shapes, &contradictions);
    let contradictions = menisci::explained(&contradictions, &swaps);
    // In meniscus order, so each meniscus's contradictions are one run.
    let mut named: Vec<Tissue> = contradictions.iter().map(|c| c.meniscus).collect();
    named.dedup();
    let described: Vec<String> = named
        .iter()
        .map(|meniscus| {
            let plates: Vec<String> = contradictions
                .iter()
                .filter(|c| c.meniscus == *meniscus)
                .map(|c| measured(&c.cartilage))
                .collect();
            let m = &each[meniscus];
            format!(
                "{meniscus} lies nearer the tibia (median {:.2} mm) and is less hollow ({:.2}: \
                 its centroid {:.2} mm from it) than {}",
                m.tibia_mm,
                m.hollowness,
                m.hole_mm,
                plates.join(" and ")
            )
        })
        .collect();
    let question = swap_question(
        &swaps,
        "is the label of a meniscus a tibial cartilage's?".to_string(),
    );
    Err(input_error(
        pipeline_path.to_path_buf(),
        format!(
            "[input]: {}; expected each meniscus a ring standing off the tibia on the \
             cartilage's rim, farther from the tibia or hollower than each tibial cartilage — \
             {question}",
            described.join(", ")
        ),
    ))
}

/// [`anatomy::check`] of the frame through the landmarks, its disagreement turned into an error
/// naming what to look at: the landmarks file for given landmarks (the pipeline file for found
/// ones), `[input]` for two tissues' labels, `[specimen] side` for the side.
fn check_anatomy(
    pipeline: &Pipeline,
    pipeline_path: &Path,
    femur_mesh: &crate::mesh::TriMesh,
    tea_frame: &Frame,
    (medial, lateral): (Point3<f64>, Point3<f64>),
    sources: &BTreeMap<String, &'static str>,
    centroids: &BTreeMap<Tissue, Point3<f64>>,
) -> Result<anatomy::Agreement, Error> {
    let side = pipeline.specimen.side;
    let disagreement =
        match anatomy::check(femur_mesh, tea_frame, (medial, lateral), side, centroids) {
            Ok(agreement) => return Ok(agreement),
            Err(d) => d,
        };
    let given = ["medial_sulcus", "lateral_epicondyle"]
        .iter()
        .all(|n| sources.get(*n) == Some(&"given"));
    let at = |p: &Point3<f64>| format!("({:.1}, {:.1}, {:.1}) mm", p.x, p.y, p.z);
    let landmarks = format!(
        "medial_sulcus at {} and lateral_epicondyle at {}",
        at(&medial),
        at(&lateral)
    );
    let message = match disagreement {
        anatomy::Disagreement::ShortTea {
            length_mm,
            width_mm,
        } => format!(
            "{landmarks} are {length_mm:.1} mm apart, where the femur is {width_mm:.1} mm wide \
             along the line joining them: expected them on opposite sides of the femur, at \
             least half that width apart"
        ),
        anatomy::Disagreement::Mirrored { pairs } => format!(
            "FemCS Y, from {landmarks}, points medially: along it {}; expected medial_sulcus on \
             the medial condyle and lateral_epicondyle on the lateral one — are the medial and \
             lateral landmarks swapped?",
            lying(&pairs)
        ),
        anatomy::Disagreement::Labels {
            contradicting,
            confirming,
        } => {
            let swapped: Vec<String> = contradicting
                .iter()
                .map(|o| format!("{} and {}", o.medial.name(), o.lateral.name()))
                .collect();
            return Err(input_error(
                pipeline_path.to_path_buf(),
                format!(
                    "[input]: along FemCS Y (from {landmarks}, where {} as expected) {}; \
                     expected the lateral tissue lateral — are {} swapped in [input]?",
                    lying(&confirming),
                    lying(&contradicting),
                    swapped.join(", and ")
                ),
            ));
        }
        anatomy::Disagreement::PatellaPosterior {
            side,
            offset_mm,
            lateral_from,
        } => {
            let (name, other, anterior) = match side {
                crate::config::Side::Right => ("right", "left", "−Z"),
                crate::config::Side::Left => ("left", "right", "+Z"),
            };
            let cause = if lateral_from.is_empty() {
                format!("is this a {other} knee, or are the medial and lateral landmarks swapped?")
            } else {
                format!(
                    "FemCS Y points laterally ({}): is this a {other} knee?",
                    lying(&lateral_from)
                )
            };
            return Err(input_error(
                pipeline_path.to_path_buf(),
                format!(
                    "[specimen] side = \"{name}\": the patella lies {:.1} mm posterior of the \
                     TEA midpoint, anterior being FemCS {anterior} on a {name} knee (FemCS Y \
                     from {landmarks}); expected it anterior — {cause}",
                    -offset_mm
                ),
            ));
        }
    };
    Err(match pipeline.input.landmarks_file().filter(|_| given) {
        Some(path) => Error::Points(io::points::PointsError {
            path: path.to_path_buf(),
            message,
        }),
        None => input_error(
            pipeline_path.to_path_buf(),
            format!("the landmarks found on the femur: {message}; give them in [input] landmarks"),
        ),
    })
}

/// Run the mesh stages and the frames, and write all outputs into `out_dir`.
pub fn run(
    pipeline: &Pipeline,
    pipeline_path: &Path,
    out_dir: &Path,
    ui: &Ui,
) -> Result<CoordsStage, Error> {
    // Every input read once, here: the mesh stage digests the bytes parsed.
    let files = io::digest::ReadFiles::read(&pipeline.input_files());
    let bytes = |path: &Path| {
        files
            .bytes(path)
            .map_err(|why| io::points::unreadable(path, &why))
    };
    let given = match pipeline.input.landmarks_file() {
        Some(path) => Some(io::points::parse_landmarks(path, &bytes(path)?)?),
        None => None,
    };
    let not_read = landmarks_not_read(pipeline.input.landmarks_file(), given.as_ref())?;
    if !not_read.is_empty() {
        ui.note(&format!(
            "landmarks {} are not read by the frames (they read {}); they are carried into \
             femcs/landmarks.csv",
            not_read.join(", "),
            landmark_names::READ.join(", ")
        ));
    }
    let insertions = match &pipeline.input.insertions {
        Some(path) => {
            let (header, rows) = io::points::parse_insertions(path, &bytes(path)?)?;
            let fibres = ligaments::match_insertions(&rows).map_err(|e| {
                Error::Points(io::points::PointsError {
                    path: path.clone(),
                    message: e.to_string(),
                })
            })?;
            Some((header, rows, fibres))
        }
        None => None,
    };

    let meshes = segment_to_mesh::run(pipeline, &files, out_dir, ui)?;
    let smoothed = |t: Tissue| {
        meshes.smoothed_mesh(t).ok_or_else(|| {
            input_error(
                pipeline_path.to_path_buf(),
                format!("[input] has no {t}: coords needs the femur and the tibia"),
            )
        })
    };
    // Before anything is found on the femur: that it is the femur.
    let (placement, meniscus_shapes) = check_placement(&meshes, pipeline_path)?;
    // Landmarks: given ones win; the rest are found on the femur.
    let mean = |m: &crate::mesh::TriMesh| {
        Point3::from(
            m.vertices
                .iter()
                .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords)
                / m.vertices.len().max(1) as f64,
        )
    };
    let centroid = |t: Tissue| smoothed(t).ok().map(mean);
    // The femur's field, built once: for the sulcus and for the insertions' distances.
    let femur_surface = DistanceField::new(smoothed(Tissue::Femur)?)
        .ok_or(Error::Frame(LandmarkError::TooSmall.into()))?;
    let pair = |medial: Tissue, lateral: Tissue| Some((centroid(medial)?, centroid(lateral)?));
    let found = landmarks::find(
        smoothed(Tissue::Femur)?,
        &femur_surface,
        pipeline.specimen.side,
        &landmarks::Hints {
            fibula: centroid(Tissue::Fibula),
            patella: centroid(Tissue::Patella),
            menisci: pair(Tissue::MedialMeniscus, Tissue::LateralMeniscus),
            tibial_cartilages: pair(
                Tissue::MedialTibialCartilage,
                Tissue::LateralTibialCartilage,
            ),
        },
    )
    .map_err(|e| Error::Frame(e.into()))?;
    let found_points: BTreeMap<String, Point3<f64>> = [
        ("medial_epicondyle", found.medial_epicondyle),
        ("lateral_epicondyle", found.lateral_epicondyle),
        ("medial_sulcus", found.medial_sulcus),
    ]
    .into_iter()
    .map(|(n, p)| (n.to_string(), Point3::from(p)))
    .collect();
    // A femoral landmark lies on the bone: a given one far from it is in other units or
    // another frame, and would silently tilt or move FemCS.
    let given_distance_to_femur_mm: BTreeMap<String, f64> = given
        .iter()
        .flatten()
        .filter(|(name, _)| found_points.contains_key(*name))
        .map(|(name, p)| (name.clone(), (femur_surface.closest_point(p) - p).norm()))
        .collect();
    let limit_mm = pipeline.frames.femur.max_landmark_distance_mm;
    if let (Some(path), Some((name, distance_mm))) = (
        pipeline.input.landmarks_file(),
        given_distance_to_femur_mm
            .iter()
            .find(|(_, d)| **d > limit_mm),
    ) {
        return Err(Error::Points(io::points::PointsError {
            path: path.to_path_buf(),
            message: format!(
                "landmark {name} lies {distance_mm:.1} mm from the femur surface, expected \
                 within {limit_mm} mm ([frames.femur] max_landmark_distance_mm): landmarks are \
                 scanner millimetres, the label map's frame"
            ),
        }));
    }
    let mut landmarks_used = given.clone().unwrap_or_default();
    let mut sources = BTreeMap::new();
    let mut given_vs_found_mm = BTreeMap::new();
    for (name, p) in &found_points {
        match landmarks_used.get(name) {
            Some(g) => {
                given_vs_found_mm.insert(name.clone(), (g - p).norm());
                sources.insert(name.clone(), "given");
            }
            None => {
                landmarks_used.insert(name.clone(), *p);
                sources.insert(name.clone(), "found");
                ui.note(&format!(
                    "landmark {name} found automatically at ({:.1}, {:.1}, {:.1}) mm",
                    p.x, p.y, p.z
                ));
            }
        }
    }
    let (medial_sulcus, lateral_epicondyle) = (
        landmarks_used["medial_sulcus"],
        landmarks_used["lateral_epicondyle"],
    );
    let femur_frame_through = |medial: Point3<f64>, lateral: Point3<f64>| {
        femur_frame(
            smoothed(Tissue::Femur)?,
            medial,
            lateral,
            &pipeline.frames.femur,
        )
        .map_err(|e| Error::Frame(e.into()))
    };
    let (tea_frame, tea_diagnostics) = femur_frame_through(medial_sulcus, lateral_epicondyle)?;
    let anatomy = check_anatomy(
        pipeline,
        pipeline_path,
        smoothed(Tissue::Femur)?,
        &tea_frame,
        (medial_sulcus, lateral_epicondyle),
        &sources,
        &[
            Tissue::Tibia,
            Tissue::Fibula,
            Tissue::Patella,
            Tissue::MedialMeniscus,
            Tissue::LateralMeniscus,
            Tissue::MedialTibialCartilage,
            Tissue::LateralTibialCartilage,
        ]
        .into_iter()
        .filter_map(|t| Some((t, centroid(t)?)))
        .collect(),
    )?;
    let (femur, femur_diagnostics, condyle_spheres) = match pipeline.frames.femur.flexion_axis {
        FlexionAxis::Tea => (tea_frame, tea_diagnostics, None),
        FlexionAxis::CondyleSpheres => {
            let cartilage = meshes
                .smoothed_mesh(Tissue::FemoralCartilage)
                .ok_or_else(|| {
                    input_error(
                        pipeline_path.to_path_buf(),
                        "[frames.femur] flexion_axis = \"condyle_spheres\" needs the femoral \
                         cartilage: expected femoral_cartilage in [input]"
                            .into(),
                    )
                })?;
            let spheres =
                condyle_axis::condyle_spheres(cartilage, &tea_frame, pipeline.specimen.side)
                    .map_err(|m| Error::Frame(FemurFrameError::CondyleSpheres(m).into()))?;
            let (medial, lateral) = spheres.centres();
            let (frame, diagnostics) = femur_frame_through(medial, lateral)?;
            (frame, diagnostics, Some(spheres))
        }
    };
    let (tibia, tibia_diagnostics) =
        tibia_frame(smoothed(Tissue::Tibia)?, &femur, &pipeline.frames.tibia)
            .map_err(|e| Error::Frame(e.into()))?;

    let femur_from_scanner = femur.frame_from_scanner();
    if let (Some((_, _, fibres)), Some(path)) = (&insertions, &pipeline.input.insertions) {
        let wrong = insertion_sides::wrong_sides(fibres, &femur_from_scanner);
        if !wrong.is_empty() {
            let each: Vec<String> = wrong.iter().map(ToString::to_string).collect();
            return Err(Error::Points(io::points::PointsError {
                path: path.clone(),
                message: format!(
                    "{}: are medial and lateral structures' rows swapped, or the points the \
                     other knee's?",
                    each.join("; ")
                ),
            }));
        }
    }
    let imaged = imaged_pose(&femur, &tibia, pipeline.specimen.side);
    let warnings: Vec<String> = imaged_pose::implausible(&imaged).into_iter().collect();
    for w in &warnings {
        ui.note(&format!("warning: {w}"));
    }
    let json = FramesJson {
        side: pipeline.specimen.side,
        femur: (&femur).into(),
        tibia: (&tibia).into(),
        femur_from_scanner: femur.frame_from_scanner_rows(),
        tibia_from_scanner: tibia.frame_from_scanner_rows(),
        femur_diagnostics: &femur_diagnostics,
        condyle_spheres,
        tibia_diagnostics: &tibia_diagnostics,
        landmarks: LandmarksJson {
            used: landmarks_used
                .iter()
                .filter(|(n, _)| landmark_names::READ.contains(&n.as_str()))
                .map(|(n, p)| (n.clone(), p.coords.into()))
                .collect(),
            not_read: &not_read,
            sources: &sources,
            found: &found,
            given_vs_found_mm: &given_vs_found_mm,
            given_distance_to_femur_mm: &given_distance_to_femur_mm,
        },
        placement,
        meniscus_shapes,
        anatomy,
        imaged_pose: imaged,
        warnings,
    };
    let path = out_dir.join("frames.json");
    io::atomic::write_bytes(
        &path,
        &serde_json::to_vec_pretty(&json).expect("frames serialise"),
    )
    .map_err(output(&path))?;

    let femcs = out_dir.join("femcs");
    // Every smoothed mesh in FemCS, once: written here and cut below.
    let femcs_meshes: BTreeMap<Tissue, crate::mesh::TriMesh> = meshes
        .surfaces
        .iter()
        .zip(&meshes.smoothed)
        .map(|(s, (mesh, _))| {
            let mut m = mesh.clone();
            m.map_vertices(|p| femur_from_scanner * p);
            (s.tissue, m)
        })
        .collect();
    for (tissue, m) in &femcs_meshes {
        let path = femcs.join(format!("{}.stl", tissue.name()));
        io::stl::write(&path, m, tissue.name(), pipeline.mesh.stl).map_err(output(&path))?;
    }
    let in_femcs: BTreeMap<String, Point3<f64>> = landmarks_used
        .iter()
        .map(|(n, p)| (n.clone(), femur_from_scanner * p))
        .collect();
    let path = femcs.join("landmarks.csv");
    io::atomic::write_bytes(&path, io::points::landmarks_csv(&in_femcs).as_bytes())
        .map_err(output(&path))?;
    if let Some((header, rows, fibres)) = &insertions {
        let path = out_dir.join("ligaments.json");
        let json = fibres_json(fibres, &femur_from_scanner, &femur_surface, &|body| {
            Tissue::ALL
                .into_iter()
                .find(|t| t.name() == body)
                .and_then(|t| smoothed(t).ok())
        });
        io::atomic::write_bytes(
            &path,
            &serde_json::to_vec_pretty(&json).expect("fibres serialise"),
        )
        .map_err(output(&path))?;
        let moved: Vec<_> = rows
            .iter()
            .map(|r| io::points::Insertion {
                point_mm: femur_from_scanner * r.point_mm,
                ..r.clone()
            })
            .collect();
        let path = femcs.join("insertions.csv");
        io::atomic::write_bytes(&path, io::points::insertions_csv(header, &moved).as_bytes())
            .map_err(output(&path))?;
    }
    // Cutting, in FemCS.
    let anterior = match pipeline.specimen.side {
        crate::config::Side::Left => nalgebra::Vector3::z(),
        crate::config::Side::Right => -nalgebra::Vector3::z(),
    };
    let mut cuts = CutsJson::default();
    let mut femcs_parts: BTreeMap<String, crate::mesh::TriMesh> = femcs_meshes
        .iter()
        .map(|(t, m)| (t.name().to_string(), m.clone()))
        .collect();
    for (tissue, names) in [
        (
            Tissue::FemoralCartilage,
            ["medial_femoral_cartilage", "lateral_femoral_cartilage"],
        ),
        (
            Tissue::TibialCartilage,
            ["medial_tibial_cartilage", "lateral_tibial_cartilage"],
        ),
    ] {
        if let Some(mesh) = femcs_meshes.get(&tissue) {
            let split = cut::split_medial_lateral(tissue.name(), mesh, &pipeline.cut)
                .map_err(cutting_error(pipeline_path))?;
            for (name, piece) in names.iter().zip([&split.medial, &split.lateral]) {
                let path = femcs.join(format!("{name}.stl"));
                io::stl::write(&path, piece, name, pipeline.mesh.stl).map_err(output(&path))?;
                femcs_parts.insert(name.to_string(), piece.clone());
            }
            cuts.splits.insert(tissue.name(), split);
        }
    }
    for tissue in [Tissue::MedialMeniscus, Tissue::LateralMeniscus] {
        if let Some(mesh) = femcs_meshes.get(&tissue) {
            let w = cut::wedges(tissue.name(), mesh, anterior, &pipeline.cut)
                .map_err(cutting_error(pipeline_path))?;
            for wedge in &w.wedges {
                let path = femcs
                    .join(tissue.name())
                    .join(format!("wedge_{:02}.stl", wedge.number));
                io::stl::write(
                    &path,
                    &wedge.mesh,
                    &format!("{}_{:02}", tissue.name(), wedge.number),
                    pipeline.mesh.stl,
                )
                .map_err(output(&path))?;
            }
            cuts.menisci.insert(tissue.name(), w);
        }
    }
    for (tissue, split) in &cuts.splits {
        ui.detail(&format!(
            "cut: {tissue} split medial/lateral through FemCS y = {:.2} mm ({}), {:.0} / {:.0} mm³",
            split.point_mm[1], split.placed, split.medial_volume_mm3, split.lateral_volume_mm3
        ));
    }
    ui.detail(&format!(
        "frames: tibial ellipse slice {} of {}",
        tibia_diagnostics.chosen + 1,
        tibia_diagnostics.slices.len()
    ));
    let path = out_dir.join("cuts.json");
    io::atomic::write_bytes(
        &path,
        &serde_json::to_vec_pretty(&cuts).expect("cuts serialise"),
    )
    .map_err(output(&path))?;
    let path = out_dir.join("qc").join("meniscus_wedges.png");
    io::atomic::write_bytes(&path, &wedge_picture(&cuts, pipeline.specimen.side))
        .map_err(output(&path))?;

    let path = out_dir.join("qc").join("tibial_ellipses.png");
    io::atomic::write_bytes(
        &path,
        &ellipse_picture(&tibia_diagnostics, pipeline.specimen.side),
    )
    .map_err(output(&path))?;
    ui.note(&format!(
        "frames written to {}",
        out_dir.join("frames.json").display()
    ));
    Ok(CoordsStage {
        meshes,
        femur,
        tibia,
        femur_diagnostics,
        tibia_diagnostics,
        found_landmarks: found,
        given_vs_found_mm,
        cuts,
        femcs_parts,
        fibres_femcs: insertions.map(|(_, _, fibres)| {
            fibres
                .into_iter()
                .map(|f| ligaments::FibreEnds {
                    ends: f.ends.map(|e| io::points::Insertion {
                        point_mm: femur_from_scanner * e.point_mm,
                        ..e
                    }),
                    ..f
                })
                .collect()
        }),
    })
}

/// One fibre in `ligaments.json`: the catalogue's properties, its ends in FemCS, its length
/// in the scan's pose and how far each end lies from its body's surface.
#[derive(Serialize)]
struct FibreJson {
    #[serde(flatten)]
    spec: ligaments::FibreSpec,
    ends_femcs_mm: [[f64; 3]; 2],
    length_in_scan_mm: f64,
    surface_distance_mm: [Option<f64>; 2],
}

/// `femur_surface`: the femur's field, already built; the other tissues' are built here.
fn fibres_json<'m>(
    fibres: &[ligaments::FibreEnds],
    femur_from_scanner: &nalgebra::Isometry3<f64>,
    femur_surface: &DistanceField,
    surface: &dyn Fn(&str) -> Option<&'m crate::mesh::TriMesh>,
) -> Vec<FibreJson> {
    // Only the surfaces an insertion lies on, built side by side.
    let meshes: BTreeMap<&str, &crate::mesh::TriMesh> = Tissue::ALL
        .into_iter()
        .filter(|t| *t != Tissue::Femur)
        .filter(|t| {
            fibres
                .iter()
                .any(|f| f.ends.iter().any(|e| e.body == t.name()))
        })
        .filter_map(|t| Some((t.name(), surface(t.name())?)))
        .collect();
    let fields: BTreeMap<&str, Option<DistanceField>> = meshes
        .into_par_iter()
        .map(|(name, mesh)| (name, DistanceField::new(mesh)))
        .collect();
    fibres
        .iter()
        .map(|f| {
            let distance = |i: usize| {
                let end = &f.ends[i];
                let field = match end.body.as_str() {
                    "femur" => femur_surface,
                    body => fields.get(body)?.as_ref()?,
                };
                let probe = crate::mesh::TriMesh {
                    vertices: vec![end.point_mm],
                    triangles: vec![],
                };
                field.distances(&probe).first().copied()
            };
            let [a, b] = [0, 1].map(|i| femur_from_scanner * f.ends[i].point_mm);
            FibreJson {
                spec: f.spec,
                ends_femcs_mm: [a.coords.into(), b.coords.into()],
                length_in_scan_mm: (b - a).norm(),
                surface_distance_mm: [distance(0), distance(1)],
            }
        })
        .collect()
}

/// `cuts.json`, in FemCS.
#[derive(Default, Serialize)]
pub struct CutsJson {
    pub splits: BTreeMap<&'static str, cut::Split>,
    pub menisci: BTreeMap<&'static str, cut::Wedges>,
}

/// For a picture from above with anterior up, in a bone `frame` (FemCS or TibCS, whose Z is
/// posterior on a right knee and anterior on a left one): the sign that turns Z into
/// anterior, and the axis's label.
fn anterior_up(side: crate::config::Side, frame: &str) -> (f64, String) {
    let sign = crate::frames::grood_suntay::side_sign(side);
    let z = if sign < 0.0 { "−Z" } else { "Z" };
    (sign, format!("anterior (mm, {frame} {z})"))
}

/// Both menisci seen along FemCS X from above, to scale, anterior up whichever the `side`:
/// wedges in alternating colours, each numbered as its STL file, and each meniscus's wedge
/// axis with the meniscus's name.
fn wedge_picture(cuts: &CutsJson, side: crate::config::Side) -> Vec<u8> {
    use crate::report::plots::{render_shapes, Shapes};
    let (anterior, y_label) = anterior_up(side, "FemCS");
    let seen = |p: [f64; 3]| (p[1], anterior * p[2]);
    let mut groups = [("odd wedges", vec![]), ("even wedges", vec![])];
    let mut notes = vec![];
    for (meniscus, wedges) in &cuts.menisci {
        for wedge in &wedges.wedges {
            let triangles = &mut groups[1 - wedge.number % 2].1;
            for t in 0..wedge.mesh.triangles.len() {
                triangles.push(wedge.mesh.corners(t).map(|c| seen(c.coords.into())));
            }
            notes.push((wedge.number.to_string(), seen(wedge.centroid_mm)));
        }
        // Its name below its axis's mark, inside the ring.
        let (y, up) = seen(wedges.axis_point_mm);
        notes.push((meniscus.replace('_', " "), (y, up - 3.0)));
    }
    let shapes = Shapes {
        title: "meniscus wedges from above, numbered from the anterior horn".into(),
        x_label: "lateral (mm, FemCS Y)".into(),
        y_label,
        groups: groups
            .into_iter()
            .map(|(name, triangles)| (name.to_string(), triangles))
            .collect(),
        marks: vec![(
            "wedge axis".into(),
            cuts.menisci
                .values()
                .map(|w| seen(w.axis_point_mm))
                .collect(),
        )],
        notes,
    };
    render_shapes(&shapes, (900, 600))
}

/// The tibial ellipse picture (see the module docs): two 600 × 480 px panels, the right one
/// to scale, with the knee's anterior up whichever its `side`.
fn ellipse_picture(d: &TibiaDiagnostics, side: crate::config::Side) -> Vec<u8> {
    use crate::report::plots::{render, Plot, Series};
    let sums: Vec<(f64, f64)> = d
        .slices
        .iter()
        .map(|s| (s.depth_mm, 2.0 * (s.semi_major_mm + s.semi_minor_mm)))
        .collect();
    let series = |name: &str, points: Vec<(f64, f64)>, dots: bool| Series {
        name: name.into(),
        points,
        highlight: true,
        dots,
    };
    let slices = Plot {
        title: "the tibia's slices: the most contoured is TibCS's".into(),
        x_label: "depth below the tibia's proximal end (mm)".into(),
        y_label: "major + minor axis of its ellipse (mm)".into(),
        series: vec![
            series("each slice", sums.clone(), false),
            series(
                "most contoured",
                sums.get(d.chosen).into_iter().copied().collect(),
                true,
            ),
        ],
        equal_axes: false,
    };
    let (anterior, y_label) = anterior_up(side, "TibCS");
    let mut contour: Vec<(f64, f64)> = d
        .chosen_contour
        .iter()
        .map(|p| (p[0], anterior * p[1]))
        .collect();
    contour.extend(contour.first().copied());
    let mut section = vec![series("contour", contour, false)];
    if let Some(e) = &d.chosen_ellipse {
        // In TibCS the ellipse is centred at the origin with its major axis along Y.
        let outline = (0..=360)
            .map(|i| f64::from(i).to_radians())
            .map(|t| (e.semi_major * t.cos(), e.semi_minor * t.sin()))
            .collect();
        section.push(series("fitted ellipse", outline, false));
        section.push(series("TibCS origin", vec![(0.0, 0.0)], true));
    }
    let chosen = Plot {
        title: "the most contoured slice, from above".into(),
        x_label: "lateral (mm, TibCS Y)".into(),
        y_label,
        series: section,
        equal_axes: true,
    };
    render(&[slices, chosen], 2, (600, 480)).png
}
