//! texsim stage models: fixed-point formats, functional units, the stage kernels and their f64
//! float references. No timing lives here.

pub mod bc7;
pub mod config;
pub mod cost;
pub mod error;
pub mod fixed;
pub mod formats;
pub mod signals;
pub mod srgb;
pub mod stages;
pub mod tally;
pub mod texture;
pub mod timing_config;
pub mod units;
pub mod wide;

#[cfg(test)]
mod test_support;
