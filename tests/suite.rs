//! The integration tests, in one binary (one link instead of eleven; `cargo test --workspace`
//! runs it). Each module tests one area; `common` holds what they share.

mod common;
mod cost;
mod cube;

mod determinism;
mod effects;
mod footprint;
mod formats;
mod gltf;
mod golden;
mod hard_cases;
mod hostile;
mod limits;
mod nothing_lost;
mod plots;
mod point_filter;
mod regions;
mod rtl;
mod scene_record;
mod spine;
mod srgb_target;
mod sweep;
mod timing;
mod trace_format;
mod truth;
