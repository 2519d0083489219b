//! Force laws and the functions they are written with. Each module holds one law: its
//! equation in the docs, units in every parameter, value and derivatives.

pub mod akima;
pub mod contact;
pub mod impact;
pub mod ligament;
pub mod local_projection;
pub mod merge_tree;
pub mod step;
pub mod wedge_joint;
