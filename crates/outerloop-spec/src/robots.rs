//! Robot models by name: the built-in KUKA models of `outerloop::kinematics::models` and the
//! arms shipped as URDF files (`crates/outerloop-spec/robots/`), and any other serial 6-axis arm
//! from a URDF file ([`from_urdf`]).
//!
//! A URDF chain runs from a named base link to a named tip link: its six revolute (or
//! continuous) joints become the chain's joints, fixed joints fold into the next joint's origin
//! (or the tip), and the file's position and velocity limits become the robot's. Inverse
//! kinematics: closed form (OPW, or the UR form of offset wrists) where the shipped model gives
//! its parameters — checked against the URDF's chain in the tests — else damped least squares
//! on the chain.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use outerloop::kinematics::chain::{DOF, JointSpec, SerialChain};
use outerloop::kinematics::models;
use outerloop::kinematics::opw::OpwParameters;
use outerloop::kinematics::robot::{JointLimit, Robot};
use outerloop::kinematics::ur::UrParameters;

/// A URDF shipped with outerloop.
struct Shipped {
    name: &'static str,
    description: &'static str,
    urdf: &'static str,
    base: &'static str,
    tip: &'static str,
    /// The closed form's parameters as written (checked against the chain in the tests);
    /// both `None`: detected from the chain, behind its fixed frames.
    opw: Option<OpwParameters>,
    ur: Option<UrParameters>,
    /// Start postures found from KUKA's home (the first shipped arms' experiments were); else
    /// the arm's zero posture is the hint.
    kuka_home: bool,
}

impl Shipped {
    /// An arm from a public description whose closed form is detected from its chain, tip
    /// `tool0`, starting from its zero posture hint.
    const fn detected(
        name: &'static str,
        description: &'static str,
        urdf: &'static str,
        base: &'static str,
    ) -> Shipped {
        Shipped {
            name,
            description,
            urdf,
            base,
            tip: "tool0",
            opw: None,
            ur: None,
            kuka_home: false,
        }
    }
}

const SHIPPED: [Shipped; 5] = [
    Shipped {
        name: "irb120",
        description: "ABB IRB 120-3/0.6, URDF from ABB's product specification (robots/irb120.urdf)",
        urdf: include_str!("../robots/irb120.urdf"),
        base: "base_link",
        tip: "tool0",
        // The IRB 120's dimensions in the OPW convention: the forearm points up at θ3 = 0,
        // which is the controller's A3 = −90°.
        opw: Some(OpwParameters {
            a1: 0.0,
            a2: -0.07,
            b: 0.0,
            c1: 0.29,
            c2: 0.27,
            c3: 0.302,
            c4: 0.072,
            offsets: [0.0, 0.0, -PI / 2.0, 0.0, 0.0, 0.0],
            signs: [1.0; DOF],
        }),
        ur: None,
        kuka_home: true,
    },
    Shipped {
        name: "ur5e",
        description: "Universal Robots UR5e, URDF from UR's published DH parameters (robots/ur5e.urdf); \
                      offset wrist: UR closed-form inverse kinematics",
        urdf: include_str!("../robots/ur5e.urdf"),
        base: "base",
        tip: "tool0",
        opw: None,
        // The same DH lengths in the UR closed form (checked against the URDF chain).
        ur: Some(UrParameters {
            d1: 0.1625,
            a2: -0.425,
            a3: -0.3922,
            d4: 0.1333,
            d5: 0.0997,
            d6: 0.0996,
        }),
        kuka_home: true,
    },
    Shipped::detected(
        "irb2400",
        "ABB IRB 2400, URDF from ROS-Industrial's abb_irb2400_support (robots/irb2400.urdf); \
                      OPW closed form detected from the chain",
        include_str!("../robots/irb2400.urdf"),
        "base_link",
    ),
    Shipped::detected(
        "m10ia",
        "FANUC M-10iA, URDF from ROS-Industrial's fanuc_m10ia_support (robots/m10ia.urdf); \
                      OPW closed form detected from the chain",
        include_str!("../robots/m10ia.urdf"),
        "base_link",
    ),
    Shipped::detected(
        "ur10e",
        "Universal Robots UR10e, URDF from UR's ROS 2 description (robots/ur10e.urdf); \
                      UR closed form detected from the chain",
        include_str!("../robots/ur10e.urdf"),
        "base",
    ),
];

/// Every name [`by_name`] accepts.
pub const NAMES: &str = "kr6-2, kr6-r900-sixx, irb120, ur5e, irb2400, m10ia, ur10e";

/// A robot model by its command-line name: a built-in KUKA model or a shipped URDF.
pub fn by_name(name: &str) -> Result<Robot, String> {
    if let Ok(r) = models::by_name(name) {
        return Ok(r);
    }
    let Some(s) = SHIPPED.iter().find(|s| s.name == name) else {
        return Err(format!("unknown robot model '{name}' (known: {NAMES})"));
    };
    let mut r = from_urdf(s.urdf, &format!("robots/{name}.urdf"), s.base, s.tip)?;
    r.name = s.name.to_owned();
    r.description = s.description.to_owned();
    if s.opw.is_some() || s.ur.is_some() {
        r.opw = s.opw;
        r.ur = s.ur;
        r.frames = outerloop::kinematics::ClosedFormFrames::identity();
    } else if r.opw.is_none() && r.ur.is_none() {
        return Err(format!(
            "robots/{name}.urdf: no closed form detected (the shipped arm must have one)"
        ));
    }
    if s.kuka_home {
        // The experiments' start postures on these arms were found from KUKA's home.
        r.home = Some(outerloop::kinematics::models::KUKA_HOME);
    }
    Ok(r)
}

/// The shipped URDF of a model, if it is one (for `outerloop robots --urdf`).
pub fn shipped_urdf(name: &str) -> Option<&'static str> {
    SHIPPED.iter().find(|s| s.name == name).map(|s| s.urdf)
}

/// Deepest element nesting read from a URDF (a robot is nested about six deep; 100,000 nested
/// elements overflowed the XML parser's stack).
pub const MAX_URDF_DEPTH: usize = 64;

/// Largest joint origin offset accepted, m.
pub const MAX_ORIGIN_M: f64 = 1000.0;

/// Refuses XML nested deeper than [`MAX_URDF_DEPTH`] before any parser sees it.
fn check_depth(text: &str, file: &str) -> Result<(), String> {
    let b = text.as_bytes();
    let (mut depth, mut i) = (0usize, 0usize);
    let skip_to = |from: usize, end: &str| {
        text[from..]
            .find(end)
            .map_or(b.len(), |k| from + k + end.len())
    };
    while i < b.len() {
        if b[i] != b'<' {
            i += 1;
            continue;
        }
        let rest = &text[i..];
        if rest.starts_with("<!--") {
            i = skip_to(i, "-->");
        } else if rest.starts_with("<![CDATA[") {
            i = skip_to(i, "]]>");
        } else if rest.starts_with("<?") {
            i = skip_to(i, "?>");
        } else if rest.starts_with("<!") {
            i = skip_to(i, ">");
        } else if rest.starts_with("</") {
            depth = depth.saturating_sub(1);
            i = skip_to(i, ">");
        } else {
            let end = skip_to(i, ">");
            if !text[i..end].ends_with("/>") {
                depth += 1;
                if depth > MAX_URDF_DEPTH {
                    return Err(format!(
                        "{file}: elements nested deeper than {MAX_URDF_DEPTH}: not a robot description"
                    ));
                }
            }
            i = end;
        }
    }
    Ok(())
}

/// A URDF is a tree: every link has at most one parent joint, and following parents from any
/// link ends at a root (a loop beside the arm gave a pose that depended on the joints' order).
/// Linear in the joints (a file may hold many).
fn check_tree(u: &urdf_rs::Robot, file: &str) -> Result<(), String> {
    use std::collections::HashMap;
    // Child link → its parent joint.
    let mut parent: HashMap<&str, &urdf_rs::Joint> = HashMap::with_capacity(u.joints.len());
    for j in &u.joints {
        if let Some(first) = parent.insert(j.child.link.as_str(), j) {
            return Err(format!(
                "{file}: link \"{}\" has 2 parent joints ({}, {}): a URDF is a tree, one parent per link",
                j.child.link, first.name, j.name
            ));
        }
    }
    // Walk up from every link once; a link met again on the same walk closes a loop.
    let mut done: HashMap<&str, bool> = HashMap::with_capacity(parent.len());
    for start in parent.keys() {
        let mut at = *start;
        let mut walk = Vec::new();
        while let Some(j) = parent.get(at) {
            match done.get(at) {
                Some(true) => break,
                Some(false) => {
                    return Err(format!(
                        "{file}: the joints form a loop through \"{}\": a URDF is a tree",
                        j.name
                    ));
                }
                None => {}
            }
            done.insert(at, false);
            walk.push(at);
            at = j.parent.link.as_str();
        }
        for l in walk {
            done.insert(l, true);
        }
    }
    Ok(())
}

/// The chain of `text` (a URDF document read from `file`, named in errors) from link `base`
/// to link `tip`: six revolute or continuous joints, fixed joints folded in, limits from the
/// file (a continuous joint: ±2π). Inverse kinematics by damped least squares.
pub fn from_urdf(text: &str, file: &str, base: &str, tip: &str) -> Result<Robot, String> {
    check_depth(text, file)?;
    let u = urdf_rs::read_from_string(text).map_err(|e| format!("{file}: not a URDF: {e}"))?;
    check_tree(&u, file)?;
    let (climb, path) = joint_path(&u, file, base, tip)?;
    let pose = |o: &urdf_rs::Pose, joint: &str| origin_pose(file, o, joint);
    let mut joints = Vec::with_capacity(DOF);
    let mut limits = Vec::with_capacity(DOF);
    let mut speeds = Vec::with_capacity(DOF);
    // The common ancestor's frame in the base frame (identity when the base is the ancestor).
    let mut base_in_common = Isometry3::identity();
    for j in climb {
        base_in_common = pose(&j.origin, &j.name)? * base_in_common;
    }
    let mut pending = base_in_common.inverse();
    for j in &path {
        let origin = pose(&j.origin, &j.name)?;
        match j.joint_type {
            urdf_rs::JointType::Fixed => {
                pending *= origin;
                continue;
            }
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {}
            ref other => {
                return Err(format!(
                    "{file}: joint \"{}\" is {other:?}: only revolute, continuous and fixed joints form an arm here",
                    j.name
                ));
            }
        }
        if let Some(m) = &j.mimic {
            return Err(format!(
                "{file}: joint \"{}\" is a <mimic> of \"{}\": it is not an independent joint, and an arm here has {DOF} independent joints",
                j.name, m.joint
            ));
        }
        if j.joint_type == urdf_rs::JointType::Revolute && j.limit == urdf_rs::JointLimit::default()
        {
            return Err(format!(
                "{file}: joint \"{}\" is revolute with no <limit> element: a revolute joint needs lower, upper and velocity",
                j.name
            ));
        }
        let axis = j.axis.xyz.0;
        let spec = JointSpec::urdf([0.0; 3], [0.0; 3], axis).map_err(|_| {
            format!(
                "{file}: joint \"{}\": axis {axis:?} is not a direction",
                j.name
            )
        })?;
        joints.push(JointSpec {
            origin: pending * origin,
            axis: spec.axis,
        });
        pending = Isometry3::identity();
        let (limit, velocity) = joint_limit(file, j)?;
        limits.push(limit);
        speeds.push(velocity);
    }
    if joints.len() != DOF {
        return Err(format!(
            "{file}: \"{base}\" to \"{tip}\" has {} moving joints: an arm here has {DOF}",
            joints.len()
        ));
    }
    let joints: [JointSpec; DOF] = std::array::from_fn(|i| joints[i]);
    let chain = SerialChain::new(joints, pending);
    // The closed form where the chain is an OPW arm (found and checked against the chain),
    // else damped least squares.
    let (opw, ur, frames) = outerloop::kinematics::closed::detect(&chain);
    Ok(Robot {
        name: u.name.clone(),
        description: format!(
            "{} from {file} ({base} to {tip}; inverse kinematics: {})",
            u.name,
            inverse_kinematics_in_words(opw.is_some(), ur.is_some(), frames.is_identity())
        ),
        chain,
        opw,
        ur,
        frames,
        home: None,
        limits: std::array::from_fn(|i| limits[i]),
        max_speed: std::array::from_fn(|i| speeds[i]),
    })
}

/// The joints of `u` (read from `file`) from link `base` up to the common ancestor of `base`
/// and `tip` (fixed joints only), and from there down to `tip`, in chain order.
fn joint_path<'u>(
    u: &'u urdf_rs::Robot,
    file: &str,
    base: &str,
    tip: &str,
) -> Result<(Vec<&'u urdf_rs::Joint>, Vec<&'u urdf_rs::Joint>), String> {
    for link in [base, tip] {
        if !u.links.iter().any(|l| l.name == link) {
            let names: Vec<&str> = u.links.iter().map(|l| l.name.as_str()).collect();
            return Err(format!(
                "{file}: no link \"{link}\" (the links: {})",
                names.join(", ")
            ));
        }
    }
    // Each link's joints up to the root (the tree check makes this finite and unique).
    let up = |from: &str| -> Vec<&urdf_rs::Joint> {
        let mut out: Vec<&urdf_rs::Joint> = Vec::new();
        let mut at = from;
        while let Some(j) = u.joints.iter().find(|j| j.child.link == at) {
            if out.len() > u.joints.len() {
                break;
            }
            out.push(j);
            at = &j.parent.link;
        }
        out
    };
    let (tip_up, base_up) = (up(tip), up(base));
    // The common ancestor: `base` itself, or the first link above it that `tip` descends from
    // (a sibling frame such as ROS-Industrial's `base` beside `base_link`).
    let descends = |a: &str| a == tip || tip_up.iter().any(|j| j.parent.link == a);
    let Some((rise, common)) = (0..=base_up.len())
        .map(|k| {
            let a = if k == 0 {
                base
            } else {
                base_up[k - 1].parent.link.as_str()
            };
            (k, a)
        })
        .find(|(_, a)| descends(a))
    else {
        return Err(format!(
            "{file}: link \"{tip}\" does not descend from \"{base}\" nor from any link above it"
        ));
    };
    // From `base` up to the common ancestor: fixed joints only.
    let climb = &base_up[..rise];
    if let Some(j) = climb
        .iter()
        .find(|j| j.joint_type != urdf_rs::JointType::Fixed)
    {
        if common == tip {
            return Err(format!(
                "{file}: link \"{tip}\" does not descend from \"{base}\": it is above it (base and tip swapped?)"
            ));
        }
        return Err(format!(
            "{file}: base \"{base}\" hangs from \"{common}\" by the moving joint \"{}\": a base frame must be fixed to the arm's root",
            j.name
        ));
    }
    let mut path: Vec<&urdf_rs::Joint> = match tip_up.iter().position(|j| j.parent.link == common) {
        Some(k) => tip_up[..=k].to_vec(),
        None => Vec::new(),
    };
    path.reverse();
    Ok((climb.to_vec(), path))
}

/// A joint's `<origin>` as a pose, refused when not finite or beyond an arm's reach.
fn origin_pose(file: &str, o: &urdf_rs::Pose, joint: &str) -> Result<Isometry3<f64>, String> {
    let (x, r) = (o.xyz.0, o.rpy.0);
    if !x.iter().chain(&r).all(|v| v.is_finite()) {
        return Err(format!(
            "{file}: joint \"{joint}\": origin xyz {x:?} rpy {r:?} is not finite"
        ));
    }
    if x.iter().any(|v| v.abs() > MAX_ORIGIN_M) {
        return Err(format!(
            "{file}: joint \"{joint}\": origin xyz {x:?} is beyond ±{MAX_ORIGIN_M} m: not an arm's joint"
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(x[0], x[1], x[2]),
        UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
    ))
}

/// A moving joint's limits from its `<limit>` (a continuous joint: ±2π, its speed unknown
/// without one) and its speed limit, rad/s.
fn joint_limit(file: &str, j: &urdf_rs::Joint) -> Result<(JointLimit, f64), String> {
    let l = &j.limit;
    let (lower, upper) = if j.joint_type == urdf_rs::JointType::Continuous {
        (-2.0 * PI, 2.0 * PI)
    } else {
        (l.lower, l.upper)
    };
    if !(lower.is_finite() && upper.is_finite() && lower < upper) {
        return Err(format!(
            "{file}: joint \"{}\": limit lower = {lower}, upper = {upper}: need lower < upper",
            j.name
        ));
    }
    // A continuous joint without <limit> has no speed limit in the file: its speed is
    // unknown (NaN), which kinematics does not need and a run refuses by name.
    let unlimited =
        j.joint_type == urdf_rs::JointType::Continuous && j.limit == urdf_rs::JointLimit::default();
    let velocity = if unlimited { f64::NAN } else { l.velocity };
    if !(unlimited || l.velocity.is_finite() && l.velocity > 0.0) {
        return Err(format!(
            "{file}: joint \"{}\": limit velocity = {}: the arm's speed limits need a positive velocity (rad/s) on every joint",
            j.name, l.velocity
        ));
    }
    Ok((
        JointLimit {
            min: lower,
            max: upper,
        },
        velocity,
    ))
}

/// How inverse kinematics is solved, in words: a closed form (OPW or UR, behind fixed base and
/// tool frames unless `bare`), else damped least squares.
fn inverse_kinematics_in_words(opw: bool, ur: bool, bare: bool) -> &'static str {
    match (opw, ur, bare) {
        (true, _, true) => "OPW closed form, parameters detected from the chain",
        (true, _, false) => {
            "OPW closed form behind the chain's fixed base and tool frames, parameters detected from the chain"
        }
        (false, true, true) => "UR closed form, parameters detected from the chain",
        (false, true, false) => {
            "UR closed form behind the chain's fixed base and tool frames, parameters detected from the chain"
        }
        (false, false, _) => "damped least squares",
    }
}
