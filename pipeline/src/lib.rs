//! texsim pipeline: chains the stage models of `texsim-models` into a texture unit, runs
//! recorded primitives and quads through it (fixed-point or float reference), and keeps the
//! counters. The cycle model comes in a later change; this crate has no file formats.
//!
//! Dependencies point one way: models ← pipeline ← the texsim CLI.

pub mod compare;
mod compare_effects;
pub mod counters;
pub mod effects;
pub mod frame;
pub mod run;
pub mod scene;
pub mod timing;

pub use counters::Counters;
pub use frame::Frame;
pub use run::{
    fixed_replay, float_replay, timed_replay, FixedPipeline, FloatPipeline, Replay, ReplayResult,
    Stages,
};
pub use scene::{
    BumpField, EnvSource, MaterialIn, PrimitiveIn, QuadIn, SceneData, SceneError, ShadingIn, Sink,
};
