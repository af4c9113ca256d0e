//! texsim pipeline: chains the stage models of `texsim-models` into a texture unit, runs
//! recorded primitives and quads through it (fixed-point with or without the cycle model, or
//! the float reference), compares the two stage by stage, and keeps the counters. This crate
//! has no file formats.
//!
//! Dependencies point one way: models ← pipeline ← the texsim CLI.

mod chain;
pub mod compare;
pub mod counters;
pub mod effects;
pub mod fixed;
pub mod float;
pub mod frame;
pub mod run;
pub mod scene;
pub mod stages;
pub mod tap;
pub mod timing;

pub use counters::Counters;
pub use fixed::{fixed_replay, timed_replay, timed_replay_with, FixedPipeline};
pub use float::{float_replay, FloatPipeline};
pub use frame::Frame;
pub use run::{Replay, ReplayResult};
pub use scene::{
    BumpField, EnvSource, MaterialIn, PrimitiveIn, QuadIn, SceneData, SceneError, ShadingIn, Sink,
};
pub use stages::{ModelError, Stages};
