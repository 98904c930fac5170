use nalgebra::{Unit, Vector3};
use outerloop::control::ControlLaw;
use outerloop::laws::*;
use outerloop::predict::Hold;
use outerloop::reference::{Fixed, Reference};
use outerloop::sensing::SensorModel;
use outerloop_sim::env::Environment;
use outerloop_sim::scenario::Scenario;
use outerloop_sim::sensor::SensorConfig;

fn main() {
    let mut s = Scenario::paper_cable();
    s.duration_s = 15.0;
    let b = s.build("x").unwrap();
    let x0 = b.reference.pose(0);
    let mut sim = b.sim.clone();
    // object 10 mm inward along flange x from the start pose, on the table
    let u = x0.rotation * Vector3::x();
    let obj = x0.translation.vector + u * 0.01 - Vector3::new(0.0, 0.0, 0.5);
    sim.env = Environment::Block {
        point: obj,
        normal: Unit::new_normalize(Vector3::z()),
        stiffness_n_m: f64::INFINITY,
    };
    for delay_ms in [0i64, 30, 60, 90, 120, 180, 240] {
        if let SensorConfig::Camera(c) = &mut sim.sensors[0] {
            c.timing.delay_ns = delay_ms * 1_000_000;
            c.timing.jitter_ns = 0;
            c.noise_std_m = 0.0;
            c.fov_half_width_m = 1.0;
        }
        let model = SensorModel::position(0, nalgebra::Isometry3::identity(), [true, false, false]);
        let mut pd = PdLaw::new(
            "pd",
            sim.robot.clone(),
            Fixed(x0),
            model,
            Vector3::zeros(),
            [0.3; 3],
            [0.2; 3],
        );
        let cfg = DesiredPoseConfig {
            cycle_ns: 12_000_000,
            n_d: 0,
            source: PoseSource::Measured,
            history_s: 2.0,
            smoothing: None,
        };
        let mut eq6 = DesiredPoseLaw::new(
            "eq6",
            sim.robot.clone(),
            Fixed(x0),
            model,
            Vector3::zeros(),
            Box::new(Hold::default()),
            cfg,
        )
        .unwrap();
        for law in [&mut pd as &mut dyn ControlLaw, &mut eq6] {
            let r = sim.run(law);
            let s = &r.summary;
            println!(
                "delay {delay_ms:4} {:5} stable {} final {:.2e} max {:.4} probe {:?} fault {:?}",
                s.law, s.stable, s.final_rms_error_m, s.max_error_m, s.probe_ratio, s.fault
            );
        }
    }
}
