//! The stage kernels. Each stage module holds its fixed-point kernel, its float (f64) reference
//! twin of the same algorithm, and the local error bound the compare uses to explain differences.
//!
//! Contract for every stage: the fixed kernel uses integer arithmetic only, names the output
//! format of every rounding, counts every saturation in the `Saturations` it is given, never
//! panics on any input, and allocates nothing. The float twin computes the same algorithm on
//! `f64` with no quantization.

pub mod interp;
pub mod lod;
pub mod output;
pub mod roughness;
pub mod sampler;
pub mod setup;
pub mod shade;
pub mod shading;

/// f64's own relative precision, used as slack when a float reference value is compared with a
/// format finer than f64 can resolve.
pub const F64_SLACK: f64 = 4.0 * f64::EPSILON;
pub mod aniso;
pub mod bump;
pub mod envmap;
pub mod ewa;
pub mod fetch;
pub mod frame;
pub mod probe;
