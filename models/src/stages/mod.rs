//! The stage kernels, one module per stage: each holds its fixed-point kernel, its float (f64)
//! twin of the same algorithm, and its compare rule, as an implementation of [`Stage`]
//! (`stage.rs` states the contract).
//!
//! Colour chain: `setup`, `interp`, then a texture filter (`filter.rs`: trilinear = `lod` +
//! `sampler`; footprint assembly and EXT = `aniso` + `probe`; EWA, float only = `ewa`), then
//! `output`. Effect chain of a shaded material: `frame` (vertex geometry, local frame), `bump`
//! (the bump/roughness pyramid fetch, through `fetch` and `roughness`), `surface` (perturbed
//! normal and reflection), `envmap` (the environment footprint and fetch), `highlight`,
//! `radiance` (and its display mapping).

pub mod aniso;
pub mod bump;
pub mod cube;
pub mod envmap;
pub mod ewa;
pub mod fetch;
pub mod filter;
pub mod frame;
pub mod highlight;
pub mod interp;
pub mod lobe;
pub mod lod;
pub mod mixture;
pub mod output;
pub mod probe;
pub mod radiance;
pub mod roughness;
pub mod sampler;
pub mod setup;
pub mod stage;
pub mod surface;
pub mod words;

pub use stage::*;

/// f64's own relative precision, used as slack when a float reference value is compared with a
/// format finer than f64 can resolve.
pub const F64_SLACK: f64 = 4.0 * f64::EPSILON;
