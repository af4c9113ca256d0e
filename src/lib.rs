//! texsim: the CLI's library: scenes, traces, replay, compare, truth and reports.

pub mod scene;
pub mod trace;
