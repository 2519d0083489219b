//! Stage 5 — the knee model (SPEC section 5). So far: the catalogue of the protocol's 45
//! ligament fibres and the validation of an insertions file against it.

pub mod ligaments;
