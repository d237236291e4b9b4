//! The `sim` target: the world of [`crate::world`] in-process, stepped as
//! fast as the CPU allows or paced to real time.

use super::target::{Command, LinkState, Refusals, Sensed, Target, TargetError, VehicleMode};
use crate::map::Map;
use crate::world::{Action, Pose, World, WorldConfig};
use std::time::{Duration, Instant};

/// The simulator behind the [`Target`] interface.
pub struct SimTarget {
    world: World,
    realtime: bool,
    started: Option<Instant>,
}

impl SimTarget {
    /// A simulated vessel at `start` on `map`.
    pub fn new(
        map: &Map,
        start: Pose,
        seed: u64,
        config: WorldConfig,
        realtime: bool,
    ) -> Result<SimTarget, TargetError> {
        let world = World::with_config(map, start, seed, config).map_err(|e| TargetError::Start(e.to_string()))?;
        Ok(SimTarget {
            world,
            realtime,
            started: None,
        })
    }

    /// Exact fixes the simulator has served.
    pub fn fixes_served(&self) -> u64 {
        self.world.gps_fixes()
    }
}

impl Target for SimTarget {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn start(&mut self) -> Result<Option<Pose>, TargetError> {
        self.started = Some(Instant::now());
        Ok(None)
    }

    fn step(&mut self, cmd: &Command) -> Result<Sensed, TargetError> {
        let mut action = cmd.action;
        if cmd.hold {
            action = Action::new(0.0, action.heading, action.exact_fix);
        }
        let out = self.world.step(action);
        if self.realtime
            && let Some(t0) = self.started
        {
            let due = t0 + Duration::from_secs_f64(out.t);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        Ok(Sensed {
            t: out.t,
            samples: out.readings.samples.to_vec(),
            gps: out.readings.gps,
            collisions: out.collisions,
            truth: Some(out.truth),
            mode: if cmd.hold {
                VehicleMode::Hold
            } else {
                VehicleMode::Guided
            },
            link: LinkState::Ok,
            fix_refused: Refusals::default(),
        })
    }

    fn stop(&mut self) -> Result<(), TargetError> {
        Ok(())
    }
}
