//! texsim: the CLI's library: scenes, traces, replay, compare, truth and reports.

pub mod atomic;
pub mod cleanup;
pub mod commands;
pub mod console;
pub mod images;
pub mod limits;
pub mod quality;
pub mod replay;
pub mod report;
pub mod scene;
pub mod testbench;
pub mod trace;
pub mod truth;
pub mod vectors;
