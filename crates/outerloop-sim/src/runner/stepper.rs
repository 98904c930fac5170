//! The simulated cell advanced cycle by cycle (`Stepper`): what the controller sees, the
//! command applied, plant and sensors run to the next cycle.

use super::*;
/// One simulated cell advanced cycle by cycle: [`Stepper::input`] gives what the controller
/// sees at cycle `k` (measured joints, the sensor samples that arrived), [`Stepper::advance`]
/// applies the command for the cycle and runs plant and sensors to the next one.
pub struct Stepper<'s> {
    sim: &'s Simulation,
    plant: RobotPlant,
    sensors: Vec<SensorSim>,
    cycle: Periodic,
    k: u64,
    delivered: Vec<SensorSample>,
    force_on_plant: bool,
}

impl Stepper<'_> {
    /// The current cycle index.
    pub fn k(&self) -> u64 {
        self.k
    }

    /// The true actual joints now.
    pub fn actual(&self) -> Joints {
        self.plant.actual()
    }

    /// Whether the plant saturated in the last cycle.
    pub fn saturated(&self) -> bool {
        self.plant.saturated()
    }

    /// Pushes the flange by `d` (m, base frame), as the runner's stability probe does.
    pub fn push(&mut self, d: &nalgebra::Vector3<f64>) {
        let (_, jac) = self.sim.robot.jacobian(&self.plant.actual());
        let twist = Vec6::new(d.x, d.y, d.z, 0.0, 0.0, 0.0);
        if let Some(dq) = jac.lu().solve(&twist) {
            self.plant.displace(&std::array::from_fn(|j| dq[j]));
        }
    }

    /// Puts the robot at rest at `q` (an operator moved it while the interface was off).
    pub fn rest_at(&mut self, q: &Joints) {
        self.plant.rest_at(q);
    }

    /// The samples captured but not yet arrived (each sensor's in arrival order): what a
    /// peer publishes at their arrival instants.
    pub fn in_flight(&self) -> impl Iterator<Item = &SensorSample> {
        self.sensors.iter().flat_map(|s| s.in_flight())
    }

    /// The controller's input at the current cycle (samples in arrival order).
    pub fn input(&mut self) -> CycleInput<'_> {
        let t_k = self.cycle.at(self.k);
        self.delivered.clear();
        for s in &mut self.sensors {
            s.deliver(t_k, &mut self.delivered);
        }
        self.delivered
            .sort_unstable_by_key(|s| (s.arrival_ns, s.sensor, s.capture_ns));
        CycleInput {
            k: self.k,
            t_ns: t_k,
            q_actual: self.plant.measured(),
            samples: &self.delivered,
        }
    }

    /// Applies `q_command` for the current cycle and advances to the next.
    pub fn advance(&mut self, q_command: &Joints) {
        let t_k = self.cycle.at(self.k);
        if self.force_on_plant {
            let q = self.plant.actual();
            let x = self.sim.robot.forward(&q);
            self.sim
                .apply_contact_torque(&mut self.plant, seconds(t_k), &q, &x);
        }
        self.plant.advance(q_command);
        self.k += 1;
        let t_next = self.cycle.at(self.k);
        for s in &mut self.sensors {
            while s.next_capture_ns() <= t_next {
                let tc = s.next_capture_ns();
                let frac = (tc - t_k) as f64 / (t_next - t_k) as f64;
                let x = self
                    .sim
                    .robot
                    .forward(&self.plant.actual_within_last_cycle(frac));
                s.capture(tc, &self.sim.env, &x);
            }
        }
    }
}

impl Simulation {
    /// The simulated cell cycle by cycle, for drivers outside the runner (e.g. a robot peer
    /// speaking a real protocol). The runner itself uses it, so both see the same cell.
    pub fn stepper(&self) -> Stepper<'_> {
        let plant = RobotPlant::new(self.plant, &self.q0, SimRng::new(self.seed, stream::PLANT));
        let mut sensors: Vec<SensorSim> = self
            .sensors
            .iter()
            .enumerate()
            .map(|(i, c)| {
                SensorSim::new(
                    i,
                    c.clone(),
                    SimRng::new(self.seed, stream::SENSOR_BASE + i as u64),
                )
            })
            .collect();
        // Captures at or before t = 0 see the start pose.
        let x0 = self.robot.forward(&self.q0);
        for s in &mut sensors {
            while s.next_capture_ns() <= 0 {
                s.capture(s.next_capture_ns(), &self.env, &x0);
            }
        }
        Stepper {
            sim: self,
            plant,
            sensors,
            cycle: Periodic {
                period_ns: self.plant.cycle_ns,
                phase_ns: 0,
            },
            k: 0,
            delivered: Vec::with_capacity(64),
            force_on_plant: self.plant.joint_compliance.iter().any(|&c| c != 0.0),
        }
    }
    pub(super) fn apply_contact_torque(
        &self,
        plant: &mut RobotPlant,
        t: f64,
        q: &Joints,
        x: &Pose,
    ) {
        let mut tau = [0.0; 6];
        for cfg in &self.sensors {
            if let SensorConfig::Force(f) = cfg {
                let (force, tip) = contact_force(f, &self.env, t, x);
                let arm = tip - x.translation.vector;
                let m = arm.cross(&force);
                let w = Vec6::new(force.x, force.y, force.z, m.x, m.y, m.z);
                let (_, jac) = self.robot.jacobian(q);
                let t_ext = jac.transpose() * w;
                for j in 0..6 {
                    tau[j] += t_ext[j];
                }
            }
        }
        plant.set_external_torque(&tau);
    }
}
