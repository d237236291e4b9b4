//! The executor: runs a compiled plan on a target. Each decision (1 Hz):
//! estimator → observation builder → policy → safety shield → target; the
//! monitor judges every objective and constraint as the run goes.

pub mod link;
pub mod mavlink;
pub mod target;
pub mod vehicle;
