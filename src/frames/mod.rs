//! Stage 3 — bone coordinate systems (`kneeprep coords`) and the Grood–Suntay joint
//! coordinates.

pub mod grood_suntay;
