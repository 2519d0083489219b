//! `[model]`: the knee model's parameters. Every default is the protocol's (SPEC section 5)
//! unless its doc says otherwise; a value given in the pipeline file is recorded as a
//! "pipeline" override in `model.json` and the report.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{ligaments, validate};

/// A toe-region shape, dimensionless: elongation as a fraction of Δt and force as a fraction
/// of K·Δt, so one shape serves every fibre of a structure whatever its length. Replace it
/// with digitised data by giving the points in the pipeline file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToeShape {
    /// u / Δt at the spline's nodes, strictly increasing from 0. At least 4 nodes (AKISPL).
    pub elongation_fraction: Vec<f64>,
    /// f* / (K Δt) at those nodes.
    pub force_fraction: Vec<f64>,
}

impl ToeShape {
    /// Check that the nodes make a toe curve: the message names the key and the node.
    pub fn validate(&self) -> Result<(), String> {
        let (e, f) = (&self.elongation_fraction, &self.force_fraction);
        if e.len() != f.len() {
            return Err(format!(
                "elongation_fraction has {} nodes and force_fraction {}, expected as many",
                e.len(),
                f.len()
            ));
        }
        if e.len() < 4 {
            return Err(format!(
                "has {} nodes, expected at least 4 (an Akima spline)",
                e.len()
            ));
        }
        if e[0] != 0.0 || f[0] != 0.0 {
            return Err(format!(
                "starts at elongation_fraction {} and force_fraction {}, expected 0 and 0: no \
                 force at the slack length",
                e[0], f[0]
            ));
        }
        if let Some(i) = (1..e.len()).find(|&i| !(e[i] > e[i - 1] && e[i].is_finite())) {
            return Err(format!(
                "elongation_fraction goes from {} to {} at node {i}, expected strictly increasing \
                 finite values",
                e[i - 1],
                e[i]
            ));
        }
        // The toe-only structures extrapolate the spline past Δt, so it must reach it.
        let last = e[e.len() - 1];
        if last < 1.0 {
            return Err(format!(
                "elongation_fraction ends at {last}, expected ≥ 1: the nodes must span the toe \
                 region up to Δt"
            ));
        }
        if let Some(i) = (1..f.len()).find(|&i| !(f[i] >= f[i - 1] && f[i].is_finite())) {
            return Err(format!(
                "force_fraction goes from {} to {} at node {i}, expected finite values that never \
                 fall: a fibre's force grows with its elongation",
                f[i - 1],
                f[i]
            ));
        }
        Ok(())
    }

    /// The Blankevoort et al. (1991) quadratic toe f* = K u² / (2 Δt) at 11 nodes: it meets the
    /// linear region with the same force (K Δt / 2) and slope (K).
    pub fn blankevoort1991() -> Self {
        let e: Vec<f64> = (0..=10).map(|i| f64::from(i) / 10.0).collect();
        let f = e.iter().map(|e| e * e / 2.0).collect();
        Self {
            elongation_fraction: e,
            force_fraction: f,
        }
    }
}

/// The spline sources of the protocol's Table 1: which structure's toe shape (and K, for the
/// toe-only structures, whose own K is 0) a fibre's structure uses.
pub fn toe_source(structure: &str) -> Option<&'static str> {
    Some(match structure {
        "ACL" => "ACL",
        "PCL" => "PCL",
        "LCL" => "LCL",
        "ALL" => "ALL",
        "POL" | "OPL" | "FFL" => "POL",
        "sMCL_Prox" | "sMCL_Dist" | "PMC" | "PLC" => "sMCL",
        _ => return None,
    })
}

/// The structures that own a toe shape.
pub const TOE_SOURCES: [&str; 6] = ["ACL", "PCL", "LCL", "ALL", "POL", "sMCL"];

/// IMPACT parameters of the contact pairs (`[model.contact]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactOptions {
    /// k of cartilage–cartilage and bone–bone pairs (N/mm^e). Default 250.
    pub cartilage_stiffness: f64,
    /// k of every pair with a meniscus wedge (N/mm^e). Default 10.
    pub meniscus_stiffness: f64,
    /// e. Default 2.2.
    pub exponent: f64,
    /// c_max (N·s/mm). Default 6.
    pub damping_n_s_per_mm: f64,
    /// Depth over which damping ramps in (mm). Default 0.5.
    pub damping_depth_mm: f64,
    /// How deep below a surface a vertex is still looked for (mm). Default 3 (not the
    /// protocol's: ADAMS searches the whole body).
    pub search_mm: f64,
}

impl Default for ContactOptions {
    fn default() -> Self {
        Self {
            cartilage_stiffness: 250.0,
            meniscus_stiffness: 10.0,
            exponent: 2.2,
            damping_n_s_per_mm: 6.0,
            damping_depth_mm: 0.5,
            search_mm: 3.0,
        }
    }
}

/// External loads on the tibia, moving with it (`[model.loads]`); 0 switches one off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoadOptions {
    /// Compression along the tibial long axis, pushing the tibia proximally (N). Default 10.
    pub compression_n: f64,
    /// Force along the tibial anterior direction (N). Default 0.
    pub anterior_n: f64,
    /// Moment turning the tibia into varus (N·mm). Default 0.
    pub varus_n_mm: f64,
    /// Moment turning the tibia internally about its long axis (N·mm). Default 0.
    pub internal_n_mm: f64,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            compression_n: 10.0,
            anterior_n: 0.0,
            varus_n_mm: 0.0,
            internal_n_mm: 0.0,
        }
    }
}

/// `[model]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelOptions {
    /// Model the patella and its ligaments. Default false. The protocol's MPFL, LPFL and
    /// patellar-tendon insertions are not among the 45 fibres of the insertions file, so
    /// `true` is refused until the catalogue has them.
    pub patellofemoral: bool,
    /// Toe strain ε_t: each fibre's Δt = ε_t · l_e. Default 0.03, the toe strain of
    /// Blankevoort et al. (1991); the protocol names the splines' sources, not Δt.
    pub toe_strain: f64,
    /// Ligament damping c_d (N·s/mm). Default 1.5.
    pub fibre_damping_n_s_per_mm: f64,
    /// An insertion further than this from its body's surface is an error (mm). Default 2.
    pub max_insertion_distance_mm: f64,
    /// Meniscus–tibial-cartilage penetration above this is removed by moving the meniscus
    /// proximally (mm). Default 0.7.
    pub meniscus_penetration_limit_mm: f64,
    /// A contact pair producing more than this at the start is flagged for the contact
    /// assessment (N). Default 10.
    pub initial_force_limit_n: f64,
    /// A fibre whose straight line lies deeper than this inside a bone passes through it (mm).
    /// Default 0.5 (the line's ends sit on the surfaces, within the mesh's discretisation).
    pub through_bone_tolerance_mm: f64,
    /// Overrides of K (N/mm), by fibre name or structure. Default none: Table 1.
    pub stiffness_n_per_mm: BTreeMap<String, f64>,
    /// Slack lengths l₀ fixed by fibre name (mm), e.g. from another model of the knee or a
    /// measurement: those fibres keep them (`SlackRule::Fixed`) and are never calibrated; a
    /// calibration group is fixed whole or not at all, and a fixed one leaves the
    /// calibration. Default none: the protocol's rules (SPEC section 6).
    pub fixed_slack_length_mm: BTreeMap<String, f64>,
    /// Structures left out of the model, as in a knee with them torn or cut (`["ACL"]`: an
    /// ACL-deficient knee): their fibres are not built, and their calibration groups go with
    /// them; the other groups are calibrated to their targets as before. Names as in the
    /// catalogue (Table 1: `ACL`, `PCL`, `sMCL_Prox`, `MM_horn`, …); with both `sMCL_Prox`
    /// and `sMCL_Dist` the wrapping spheres go too. Default none: the intact knee.
    pub resected_structures: Vec<String>,
    /// Toe shapes by spline source (ACL, PCL, LCL, ALL, POL, sMCL). Default: all
    /// [`ToeShape::blankevoort1991`].
    pub toe: BTreeMap<String, ToeShape>,
    /// sMCL wrapping sphere diameter (mm). Default 1.
    pub smcl_sphere_diameter_mm: f64,
    /// sMCL wrapping sphere mass (kg). Default 0.001.
    pub smcl_sphere_mass_kg: f64,
    /// Stiffness of the sphere–tibia and sphere–sphere springs (N/mm). Default 5.
    pub smcl_sphere_spring_n_per_mm: f64,
    pub contact: ContactOptions,
    pub loads: LoadOptions,
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self {
            patellofemoral: false,
            toe_strain: 0.03,
            fibre_damping_n_s_per_mm: 1.5,
            max_insertion_distance_mm: 2.0,
            meniscus_penetration_limit_mm: 0.7,
            initial_force_limit_n: 10.0,
            through_bone_tolerance_mm: 0.5,
            stiffness_n_per_mm: BTreeMap::new(),
            fixed_slack_length_mm: BTreeMap::new(),
            resected_structures: vec![],
            toe: TOE_SOURCES
                .iter()
                .map(|s| (s.to_string(), ToeShape::blankevoort1991()))
                .collect(),
            smcl_sphere_diameter_mm: 1.0,
            smcl_sphere_mass_kg: 0.001,
            smcl_sphere_spring_n_per_mm: 5.0,
            contact: ContactOptions::default(),
            loads: LoadOptions::default(),
        }
    }
}

impl ModelOptions {
    /// How near an end fixed to a bone a fibre's samples are not tested against that bone
    /// (mm): twice `max_insertion_distance_mm`, since an insertion may lie that far inside it.
    pub fn insertion_skip_mm(&self) -> f64 {
        2.0 * self.max_insertion_distance_mm
    }

    /// Whether `structure` is among [`Self::resected_structures`].
    pub fn is_resected(&self, structure: &str) -> bool {
        self.resected_structures.iter().any(|s| s == structure)
    }

    /// A resected structure is one of the catalogue's, named once, and no other key sets a
    /// property of its fibres (they are not in the model to take it).
    fn validate_resected(&self) -> Result<(), String> {
        let structures = ligaments::structures();
        for (i, name) in self.resected_structures.iter().enumerate() {
            if !structures.contains(&name.as_str()) {
                return Err(format!(
                    "[model] resected_structures: {name:?} is not a structure of the catalogue, expected one of {}",
                    structures.join(", ")
                ));
            }
            if self.resected_structures[..i].contains(name) {
                return Err(format!(
                    "[model] resected_structures names {name:?} twice, expected each structure once"
                ));
            }
        }
        let set_keys = [
            ("stiffness_n_per_mm", self.stiffness_n_per_mm.keys()),
            ("fixed_slack_length_mm", self.fixed_slack_length_mm.keys()),
        ];
        for (table, keys) in set_keys {
            for key in keys {
                if let Some(structure) =
                    ligaments::structure_of(key).filter(|s| self.is_resected(s))
                {
                    return Err(format!(
                        "[model.{table}] {key}: {structure} is in resected_structures, expected no property for a structure left out of the model"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Check ranges and names; the message names the key and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |key: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(format!("[model] {key} is {v}, expected a positive number"))
            }
        };
        // As `model.json` is held to: what the pipeline builds, `simulate` must take.
        let at_most = |key: &str, v: f64, max: f64| {
            positive(key, v)?;
            if v <= max {
                Ok(())
            } else {
                Err(format!(
                    "[model] {key} is {}, expected at most {}",
                    validate::shown(v),
                    validate::shown(max)
                ))
            }
        };
        let stiffness = |key: &str, v: f64| at_most(key, v, validate::MAX_STIFFNESS);
        if !(self.toe_strain > 0.0 && self.toe_strain <= 0.2) {
            return Err(format!(
                "[model] toe_strain is {}, expected 0 < strain ≤ 0.2",
                self.toe_strain
            ));
        }
        positive("max_insertion_distance_mm", self.max_insertion_distance_mm)?;
        positive(
            "meniscus_penetration_limit_mm",
            self.meniscus_penetration_limit_mm,
        )?;
        positive("initial_force_limit_n", self.initial_force_limit_n)?;
        positive("through_bone_tolerance_mm", self.through_bone_tolerance_mm)?;
        positive("smcl_sphere_diameter_mm", self.smcl_sphere_diameter_mm)?;
        positive("smcl_sphere_mass_kg", self.smcl_sphere_mass_kg)?;
        stiffness(
            "smcl_sphere_spring_n_per_mm",
            self.smcl_sphere_spring_n_per_mm,
        )?;
        if !(self.fibre_damping_n_s_per_mm >= 0.0 && self.fibre_damping_n_s_per_mm.is_finite()) {
            return Err(format!(
                "[model] fibre_damping_n_s_per_mm is {}, expected ≥ 0",
                self.fibre_damping_n_s_per_mm
            ));
        }
        let c = &self.contact;
        stiffness("contact.cartilage_stiffness", c.cartilage_stiffness)?;
        stiffness("contact.meniscus_stiffness", c.meniscus_stiffness)?;
        at_most("contact.exponent", c.exponent, validate::MAX_EXPONENT)?;
        positive("contact.damping_depth_mm", c.damping_depth_mm)?;
        positive("contact.search_mm", c.search_mm)?;
        if c.damping_n_s_per_mm < 0.0 {
            return Err("[model.contact] damping_n_s_per_mm is negative, expected ≥ 0".into());
        }
        for (key, k) in &self.stiffness_n_per_mm {
            if ligaments::structure_of(key).is_none() {
                return Err(format!(
                    "[model.stiffness_n_per_mm] {key}: expected a fibre or structure name of the catalogue"
                ));
            }
            stiffness(&format!("stiffness_n_per_mm.{key}"), *k)?;
        }
        for (key, l0) in &self.fixed_slack_length_mm {
            if !crate::model::ligaments::FIBRES
                .iter()
                .any(|f| f.name == key)
            {
                return Err(format!(
                    "[model.fixed_slack_length_mm] {key}: expected a fibre name of the catalogue"
                ));
            }
            positive(&format!("fixed_slack_length_mm.{key}"), *l0)?;
        }
        let l = &self.loads;
        validate::loads_within_ceilings(
            "[model] loads",
            [l.compression_n, l.anterior_n, l.varus_n_mm, l.internal_n_mm],
        )?;
        self.validate_resected()?;
        for (key, shape) in &self.toe {
            if !TOE_SOURCES.contains(&key.as_str()) {
                return Err(format!(
                    "[model.toe.{key}]: expected one of {}",
                    TOE_SOURCES.join(", ")
                ));
            }
            shape
                .validate()
                .map_err(|why| format!("[model.toe.{key}] {why}"))?;
        }
        if self.patellofemoral {
            return Err("[model] patellofemoral = true: the MPFL, LPFL and patellar tendon are not in the 45-fibre insertions catalogue yet, expected false".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resecting(names: &[&str]) -> ModelOptions {
        ModelOptions {
            resected_structures: names.iter().map(|n| n.to_string()).collect(),
            ..ModelOptions::default()
        }
    }

    #[test]
    fn a_resected_structure_is_one_of_the_catalogue_named_once() {
        assert_eq!(resecting(&["ACL", "MM_horn"]).validate(), Ok(()));
        let unknown = resecting(&["MCL"]).validate().unwrap_err();
        assert!(
            unknown.contains("resected_structures: \"MCL\" is not a structure")
                && unknown.contains("sMCL_Prox"),
            "{unknown}"
        );
        let twice = resecting(&["PCL", "PCL"]).validate().unwrap_err();
        assert!(twice.contains("\"PCL\" twice"), "{twice}");
    }

    #[test]
    fn stiffnesses_and_the_exponent_have_the_ceilings_model_json_has() {
        let mut options = ModelOptions::default();
        options.contact.cartilage_stiffness = 1e300;
        assert_eq!(
            options.validate().unwrap_err(),
            "[model] contact.cartilage_stiffness is 1e300, expected at most 1e6"
        );
        let mut options = ModelOptions::default();
        options.contact.exponent = 12.0;
        assert_eq!(
            options.validate().unwrap_err(),
            "[model] contact.exponent is 12, expected at most 10"
        );
        let mut options = ModelOptions::default();
        options.stiffness_n_per_mm.insert("PCL".into(), 2e6);
        assert!(options
            .validate()
            .unwrap_err()
            .starts_with("[model] stiffness_n_per_mm.PCL is 2e6"));
        options.stiffness_n_per_mm.insert("PCL".into(), 1e6);
        assert_eq!(options.validate(), Ok(()));
    }

    #[test]
    fn loads_are_refused_past_their_ceilings_before_any_model_is_built() {
        let refused = |edit: fn(&mut LoadOptions)| {
            let mut options = ModelOptions::default();
            edit(&mut options.loads);
            options.validate().unwrap_err()
        };
        assert_eq!(
            refused(|l| l.compression_n = -10.0),
            "[model] loads.compression_n is -10, expected 0 to 5000 N"
        );
        assert_eq!(
            refused(|l| l.compression_n = 1e9),
            "[model] loads.compression_n is 1e9, expected 0 to 5000 N"
        );
        assert_eq!(
            refused(|l| l.anterior_n = f64::NAN),
            "[model] loads.anterior_n is NaN, expected -5000 to 5000 N"
        );
        assert_eq!(
            refused(|l| l.internal_n_mm = -3e5),
            "[model] loads.internal_n_mm is -300000, expected -200000 to 200000 N·mm"
        );
        let at_the_ceilings = ModelOptions {
            loads: LoadOptions {
                compression_n: 5000.0,
                anterior_n: -5000.0,
                varus_n_mm: 2e5,
                internal_n_mm: -2e5,
            },
            ..Default::default()
        };
        assert_eq!(at_the_ceilings.validate(), Ok(()));
    }

    #[test]
    fn a_resected_structure_takes_no_other_property() {
        let mut stiff = resecting(&["ACL"]);
        stiff.stiffness_n_per_mm.insert("ACL_2".into(), 10.0);
        let message = stiff.validate().unwrap_err();
        assert!(
            message.starts_with("[model.stiffness_n_per_mm] ACL_2: ACL is in resected_structures"),
            "{message}"
        );
        let mut fixed = resecting(&["LCL"]);
        fixed.fixed_slack_length_mm.insert("LCL".into(), 50.0);
        assert!(fixed
            .validate()
            .unwrap_err()
            .starts_with("[model.fixed_slack_length_mm] LCL: LCL is in resected_structures"));
        let mut elsewhere = resecting(&["ACL"]);
        elsewhere.stiffness_n_per_mm.insert("PCL".into(), 10.0);
        assert_eq!(elsewhere.validate(), Ok(()));
    }

    #[test]
    fn a_toe_shape_says_which_node_is_wrong() {
        let shape = |e: &[f64], f: &[f64]| ToeShape {
            elongation_fraction: e.to_vec(),
            force_fraction: f.to_vec(),
        };
        assert_eq!(ToeShape::blankevoort1991().validate(), Ok(()));
        let digitised = shape(&[0.0, 0.3, 0.6, 1.0, 1.4], &[0.0, 0.02, 0.1, 0.5, 0.9]);
        assert_eq!(digitised.validate(), Ok(()));
        for (bad, needle) in [
            (
                shape(&[0.0, 0.5, 1.0], &[0.0, 0.1]),
                "has 3 nodes and force_fraction 2",
            ),
            (
                shape(&[0.0, 0.5, 1.0], &[0.0, 0.1, 0.5]),
                "has 3 nodes, expected at least 4",
            ),
            (
                shape(&[0.1, 0.3, 0.6, 1.0], &[0.0, 0.1, 0.2, 0.5]),
                "starts at elongation_fraction 0.1",
            ),
            (
                shape(&[0.0, 0.6, 0.3, 1.0], &[0.0, 0.1, 0.2, 0.5]),
                "goes from 0.6 to 0.3 at node 2",
            ),
            (
                shape(&[0.0, 0.3, f64::NAN, 1.0], &[0.0, 0.1, 0.2, 0.5]),
                "goes from 0.3 to NaN",
            ),
            (
                shape(&[0.0, 0.3, 0.6, 0.9], &[0.0, 0.1, 0.2, 0.5]),
                "ends at 0.9, expected ≥ 1",
            ),
            (
                shape(&[0.0, 0.3, 0.6, 1.0], &[0.0, 0.3, 0.2, 0.5]),
                "force_fraction goes from 0.3 to 0.2 at node 2",
            ),
            (
                shape(&[0.0, 0.3, 0.6, 1.0], &[0.0, 0.1, f64::INFINITY, 0.5]),
                "goes from 0.1 to inf",
            ),
        ] {
            let why = bad.validate().unwrap_err();
            assert!(why.contains(needle), "{why:?} should contain {needle:?}");
        }
        let mut options = ModelOptions::default();
        options
            .toe
            .insert("POL".into(), shape(&[0.0, 0.5, 1.0], &[0.0, 0.1, 0.5]));
        assert!(options
            .validate()
            .unwrap_err()
            .starts_with("[model.toe.POL] has 3 nodes"));
    }
}
