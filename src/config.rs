//! Pipeline files (`pipelines/*.toml`): parsed once, validated, paths resolved against the
//! file's directory. Unknown keys are errors, so a typo never falls back to a default.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::cut::CutOptions;
use crate::frames::femur::FemurFrameOptions;
use crate::frames::tibia::TibiaFrameOptions;
use crate::smooth::{Recipe, SmoothOptions};
use crate::surface::wrap::WrapOptions;
use crate::surface::SurfaceOptions;
use crate::tissue::Tissue;

/// Which knee: every sign convention depends on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

/// `[specimen]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Specimen {
    /// Used for the default output directory `out/<name>/`.
    pub name: String,
    pub side: Side,
}

/// `[input]`: either `labels` with `[input.tissues]`, or `[input.masks]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSection {
    /// One label map (NIfTI-1). Relative to the pipeline file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<PathBuf>,
    /// Tissue → label value in `labels`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tissues: Option<BTreeMap<Tissue, i32>>,
    /// Tissue → binary mask file (non-zero = tissue); all on one grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masks: Option<BTreeMap<Tissue, PathBuf>>,
    /// Landmarks CSV (`name,x_mm,y_mm,z_mm`, scanner mm), or `"auto"`. `coords` uses
    /// `medial_sulcus` and `lateral_epicondyle` from the file and finds those it lacks (all of
    /// them for `"auto"` or when no file is named).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmarks: Option<PathBuf>,
    /// Ligament insertions CSV (`fiber,body,x_mm,y_mm,z_mm`, scanner mm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub insertions: Option<PathBuf>,
}

/// `landmarks = "auto"`: a keyword, not a file; every landmark is found on the femur.
const AUTO_LANDMARKS: &str = "auto";

impl InputSection {
    /// The landmarks file, unless none is named or `landmarks = "auto"`.
    pub fn landmarks_file(&self) -> Option<&Path> {
        self.landmarks
            .as_deref()
            .filter(|p| *p != Path::new(AUTO_LANDMARKS))
    }
}

/// `[frames]`: options of the coordinate systems.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FramesOptions {
    pub femur: FemurFrameOptions,
    pub tibia: TibiaFrameOptions,
}

/// A whole pipeline file. Sections other than `[specimen]` and `[input]` are optional and
/// default to the protocol's values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    pub specimen: Specimen,
    pub input: InputSection,
    #[serde(default)]
    pub mesh: SurfaceOptions,
    #[serde(default)]
    pub wrap: WrapOptions,
    #[serde(default)]
    pub smooth: SmoothOptions,
    #[serde(default)]
    pub frames: FramesOptions,
    #[serde(default)]
    pub cut: CutOptions,
    #[serde(default)]
    pub model: crate::model::options::ModelOptions,
    #[serde(default)]
    pub simulate: crate::simulate::options::SimulateOptions,
}

/// The resolved form of `[input]`.
#[derive(Debug, Clone, PartialEq)]
pub enum SegmentationSource {
    LabelMap {
        path: PathBuf,
        tissues: BTreeMap<Tissue, i32>,
    },
    Masks(BTreeMap<Tissue, PathBuf>),
}

/// A pipeline file that failed to parse or validate.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct ConfigError {
    pub path: PathBuf,
    pub message: String,
}

impl Pipeline {
    /// Read and validate a pipeline file; relative paths become relative to its directory.
    pub fn load(path: &Path) -> Result<Pipeline, ConfigError> {
        Self::from_text(path, &Self::read_text(path)?)
    }

    /// The text of the pipeline file at `path`, for [`Self::from_text`].
    pub fn read_text(path: &Path) -> Result<String, ConfigError> {
        std::fs::read_to_string(path).map_err(|e| ConfigError {
            path: path.to_path_buf(),
            message: format!("cannot read pipeline file: {e}"),
        })
    }

    /// The pipeline file at `path` as its `text` reads (read by the caller): as [`Self::load`].
    pub fn from_text(path: &Path, text: &str) -> Result<Pipeline, ConfigError> {
        let err = |message: String| ConfigError {
            path: path.to_path_buf(),
            message,
        };
        let mut pipeline: Pipeline =
            toml::from_str(text).map_err(|e| err(format!("invalid pipeline file: {e}")))?;
        // Absolute, so that resolved.toml runs again from anywhere.
        let parent = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let base = std::path::absolute(parent).unwrap_or_else(|_| parent.to_path_buf());
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        if let Some(p) = pipeline.input.labels.as_mut() {
            resolve(p);
        }
        if let Some(masks) = pipeline.input.masks.as_mut() {
            masks.values_mut().for_each(resolve);
        }
        for p in [
            pipeline
                .input
                .landmarks
                .as_mut()
                .filter(|p| p.as_path() != Path::new(AUTO_LANDMARKS)),
            pipeline.input.insertions.as_mut(),
        ]
        .into_iter()
        .flatten()
        {
            resolve(p);
        }
        pipeline.validate().map_err(err)?;
        // Every tissue's recipe goes into resolved.toml, defaults included.
        let tissues: Vec<Tissue> = match pipeline.segmentation_source().map_err(err)? {
            SegmentationSource::LabelMap { tissues, .. } => tissues.into_keys().collect(),
            SegmentationSource::Masks(masks) => masks.into_keys().collect(),
        };
        for t in tissues {
            pipeline
                .smooth
                .tissues
                .entry(t)
                .or_insert_with(|| Recipe::default_for(t));
        }
        Ok(pipeline)
    }

    fn validate(&self) -> Result<(), String> {
        self.segmentation_source()?;
        let w = &self.wrap;
        // Upper bounds keep the padded working boxes (closing radius on every side) sane.
        if !(0.0..=20.0).contains(&w.gap_closing_mm) {
            return Err(format!(
                "[wrap] gap_closing_mm is {}, expected 0 to 20 mm",
                w.gap_closing_mm
            ));
        }
        if !(0.0..=10.0).contains(&w.smallest_detail_mm) {
            return Err(format!(
                "[wrap] smallest_detail_mm is {}, expected 0 to 10 mm",
                w.smallest_detail_mm
            ));
        }
        let guard = self.smooth.max_volume_change_percent;
        if !(guard > 0.0 && guard.is_finite()) {
            return Err(format!(
                "[smooth] max_volume_change_percent is {guard}, expected a positive percentage"
            ));
        }
        let c = &self.cut;
        expect(
            (1.0..=90.0).contains(&c.wedge_angle_deg),
            "[cut] wedge_angle_deg",
            c.wedge_angle_deg,
            "1 to 90",
        )?;
        expect(
            c.snap_mm > 0.0 && c.snap_mm < 0.1,
            "[cut] snap_mm",
            c.snap_mm,
            "0 < snap_mm < 0.1",
        )?;
        expect(
            c.center_offset_mm.is_finite(),
            "[cut] center_offset_mm",
            c.center_offset_mm,
            "a finite offset (mm)",
        )?;
        expect(
            (0.0..1.0).contains(&c.sliver_fraction),
            "[cut] sliver_fraction",
            c.sliver_fraction,
            "0 ≤ fraction < 1",
        )?;
        let t = &self.frames.tibia;
        // The lower bound keeps the slice count sane: 1e-9 mm asked for 3·10¹⁰ ellipse fits.
        expect(
            (0.05..=5.0).contains(&t.slice_step_mm),
            "[frames.tibia] slice_step_mm",
            t.slice_step_mm,
            "0.05 to 5 mm",
        )?;
        expect(
            t.search_depth_mm.is_finite() && t.search_depth_mm > t.slice_step_mm,
            "[frames.tibia] search_depth_mm",
            t.search_depth_mm,
            "a finite depth larger than slice_step_mm (mm)",
        )?;
        expect(
            t.cut_margin_mm >= 0.0 && t.cut_margin_mm.is_finite(),
            "[frames.tibia] cut_margin_mm",
            t.cut_margin_mm,
            "a finite margin ≥ 0 (mm)",
        )?;
        let f = &self.frames.femur;
        expect(
            f.shaft_fraction > 0.0 && f.shaft_fraction <= 0.5,
            "[frames.femur] shaft_fraction",
            f.shaft_fraction,
            "0 < fraction ≤ 0.5",
        )?;
        expect(
            f.max_landmark_distance_mm > 0.0 && f.max_landmark_distance_mm.is_finite(),
            "[frames.femur] max_landmark_distance_mm",
            f.max_landmark_distance_mm,
            "a positive distance (mm)",
        )?;
        // The search for a full proximal section steps inwards from the inset up to 20 mm.
        expect(
            (0.0..=20.0).contains(&f.proximal_section_inset_mm),
            "[frames.femur] proximal_section_inset_mm",
            f.proximal_section_inset_mm,
            "0 to 20 mm",
        )?;
        self.model.validate()?;
        self.simulate.validate()?;
        let sigma = self.mesh.presmooth_sigma_voxels;
        if !(0.0..=3.0).contains(&sigma) {
            return Err(format!(
                "[mesh] presmooth_sigma_voxels is {sigma}, expected 0 to 3 voxels"
            ));
        }
        let grid = self.mesh.grid_mm;
        expect(
            grid == 0.0 || (0.1..=5.0).contains(&grid),
            "[mesh] grid_mm",
            grid,
            "0 (the mask's voxel grid) or 0.1 to 5 mm",
        )?;
        if self.specimen.name.is_empty()
            || self
                .specimen
                .name
                .contains(|c: char| c == '/' || c == '\\' || c.is_control())
        {
            return Err(format!(
                "[specimen] name is {:?}, expected a non-empty name usable as a directory",
                self.specimen.name
            ));
        }
        Ok(())
    }

    /// Every input file the pipeline names, with its role (`labels`, `mask:<tissue>`,
    /// `landmarks` unless `"auto"`, `insertions`), in that order.
    pub fn input_files(&self) -> Vec<(String, PathBuf)> {
        let input = &self.input;
        let labels = input
            .labels
            .iter()
            .map(|p| ("labels".to_string(), p.clone()));
        let masks = input
            .masks
            .iter()
            .flatten()
            .map(|(t, p)| (format!("mask:{}", t.name()), p.clone()));
        let landmarks = input
            .landmarks_file()
            .map(|p| ("landmarks".to_string(), p.to_path_buf()));
        let insertions = input
            .insertions
            .iter()
            .map(|p| ("insertions".to_string(), p.clone()));
        labels
            .chain(masks)
            .chain(landmarks)
            .chain(insertions)
            .collect()
    }

    /// Where the segmentation comes from, checked for consistency.
    pub fn segmentation_source(&self) -> Result<SegmentationSource, String> {
        let input = &self.input;
        match (&input.labels, &input.tissues, &input.masks) {
            (Some(path), Some(tissues), None) => {
                if tissues.is_empty() {
                    return Err("[input.tissues] is empty, expected at least one tissue = label".into());
                }
                let mut seen: BTreeMap<i32, Tissue> = BTreeMap::new();
                for (&tissue, &label) in tissues {
                    if label == 0 {
                        return Err(format!(
                            "[input.tissues] {tissue} = 0, expected a non-zero label (0 is background)"
                        ));
                    }
                    if let Some(other) = seen.insert(label, tissue) {
                        return Err(format!(
                            "[input.tissues] {other} and {tissue} both have label {label}, expected one tissue per label"
                        ));
                    }
                }
                check_tibial_cartilage(tissues.keys())?;
                Ok(SegmentationSource::LabelMap {
                    path: path.clone(),
                    tissues: tissues.clone(),
                })
            }
            (None, None, Some(masks)) => {
                if masks.is_empty() {
                    return Err("[input.masks] is empty, expected at least one tissue = file".into());
                }
                check_tibial_cartilage(masks.keys())?;
                Ok(SegmentationSource::Masks(masks.clone()))
            }
            (Some(_), None, _) => Err("[input] labels is given without [input.tissues], expected the tissue = label table".into()),
            (None, Some(_), _) => Err("[input.tissues] is given without [input] labels, expected the label map's path".into()),
            _ => Err(
                "[input] expected either labels + [input.tissues] or [input.masks], not both and not neither".into(),
            ),
        }
    }

    /// The pipeline as it runs, every default filled in, as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a pipeline always serialises")
    }
}

/// `Ok` when `ok`, else the message every range check of a pipeline file gives:
/// `<[table] key> is <value>, expected <expected>`.
pub(crate) fn expect(
    ok: bool,
    key: &str,
    value: impl std::fmt::Display,
    expected: &str,
) -> Result<(), String> {
    if ok {
        Ok(())
    } else {
        Err(format!("{key} is {value}, expected {expected}"))
    }
}

fn check_tibial_cartilage<'a>(tissues: impl Iterator<Item = &'a Tissue>) -> Result<(), String> {
    let t: Vec<Tissue> = tissues.copied().collect();
    if t.contains(&Tissue::TibialCartilage)
        && (t.contains(&Tissue::MedialTibialCartilage)
            || t.contains(&Tissue::LateralTibialCartilage))
    {
        return Err("tibial_cartilage is given together with medial/lateral_tibial_cartilage, expected one or the other".into());
    }
    Ok(())
}
