//! Stages 6–7 — the simulation (SPEC sections 6 and 7): the model compiled into equations
//! ([`system`]), static equilibrium ([`statics`]), the contact assessment ([`assessment`]),
//! the slack-length calibration ([`calibration`]) and passive flexion, quasi-static ([`flexion`]) or dynamic ([`dynamics`]), checked for fibres through bone ([`through_bone`]) and judged against a natural knee ([`sanity`]).

pub mod assessment;
pub mod bordered;
pub mod calibration;
pub mod dynamics;
pub mod flexion;
pub mod options;
pub mod sanity;
pub mod statics;
pub mod system;
pub mod through_bone;
