//! # rail-sets
//!
//! Sound set arithmetic for continuous-time safety verification, layered as in the paper's
//! Sec. V: [`Interval`] -> [`Zonotope`] -> [`SparsePolyZonotope`] -> [`MatPolyZonotope`],
//! with the enclosures of `(cos q, sin q)` over an arc (Lemma 1, [`arc`]), the Rodrigues
//! rotation set (Lemma 2, [`rodrigues`]) and the exact zonotope-versus-oriented-box test
//! ([`obb`]). Every enclosure is sound under the floating-point rule of [`rounding`].
//! Knows no robot.

// Rounding rule 5: decisions are written as negated comparisons ("not certainly within")
// on purpose, so that a NaN, for which every comparison is false, lands on the safe side.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod arc;
pub mod interval;
pub mod matpz;
pub mod obb;
pub mod poly;
pub mod polyzonotope;
pub mod rodrigues;
pub mod rounding;
pub mod zonotope;

pub use arc::ArcEnclosure;
pub use interval::{Interval, SetError};
pub use matpz::MatPolyZonotope;
pub use obb::{unit_quaternion, zonotope_box_may_intersect, OrientedBox};
pub use poly::Poly;
pub use polyzonotope::{PolyZonotope3, SparsePolyZonotope};
pub use zonotope::Zonotope;
