//! The closed set of tissues kneeprep knows.

use serde::{Deserialize, Serialize};

/// A segmented tissue. The names are the keys of `[input.tissues]` / `[input.masks]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tissue {
    Femur,
    Tibia,
    Patella,
    Fibula,
    FemoralCartilage,
    MedialTibialCartilage,
    LateralTibialCartilage,
    /// Medial and lateral tibial cartilage given as one label (two plates).
    TibialCartilage,
    PatellarCartilage,
    MedialMeniscus,
    LateralMeniscus,
}

impl Tissue {
    pub const ALL: [Tissue; 11] = [
        Tissue::Femur,
        Tissue::Tibia,
        Tissue::Patella,
        Tissue::Fibula,
        Tissue::FemoralCartilage,
        Tissue::MedialTibialCartilage,
        Tissue::LateralTibialCartilage,
        Tissue::TibialCartilage,
        Tissue::PatellarCartilage,
        Tissue::MedialMeniscus,
        Tissue::LateralMeniscus,
    ];

    /// The snake_case name used in pipeline files and output file names.
    pub fn name(self) -> &'static str {
        match self {
            Tissue::Femur => "femur",
            Tissue::Tibia => "tibia",
            Tissue::Patella => "patella",
            Tissue::Fibula => "fibula",
            Tissue::FemoralCartilage => "femoral_cartilage",
            Tissue::MedialTibialCartilage => "medial_tibial_cartilage",
            Tissue::LateralTibialCartilage => "lateral_tibial_cartilage",
            Tissue::TibialCartilage => "tibial_cartilage",
            Tissue::PatellarCartilage => "patellar_cartilage",
            Tissue::MedialMeniscus => "medial_meniscus",
            Tissue::LateralMeniscus => "lateral_meniscus",
        }
    }

    /// The protocol's density (kg/m³): bone 1600, cartilage 1000, rigid meniscus 438.
    pub fn protocol_density_kg_per_m3(self) -> f64 {
        match self {
            Tissue::Femur | Tissue::Tibia | Tissue::Patella | Tissue::Fibula => 1600.0,
            Tissue::MedialMeniscus | Tissue::LateralMeniscus => 438.0,
            _ => 1000.0,
        }
    }

    pub fn is_bone(self) -> bool {
        matches!(
            self,
            Tissue::Femur | Tissue::Tibia | Tissue::Patella | Tissue::Fibula
        )
    }
}

impl std::fmt::Display for Tissue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
