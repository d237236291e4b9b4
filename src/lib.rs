//! `guidec`: a mission-spec compiler and executor for autonomous surface
//! vehicles that ration precise localization (GUIDE: task-specific
//! uncertainty maps and GUIDEd Soft Actor-Critic). See `ARCHITECTURE.md` for
//! the code map and the invariants.

pub mod cli;
pub mod clip;
pub mod diagnostic;
pub mod estimate;
pub mod exec;
pub mod lsp;
pub mod map;
pub mod mission;
pub mod plan;
pub mod policy;
pub mod report;
pub mod source;
pub mod tsum;
pub mod world;
pub mod yaml;
