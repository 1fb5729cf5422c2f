//! The robot model, loaded from URDF with urdf-rs and validated: the single source of the
//! kinematic, limit and inertial numbers that kinematics, the controller and the simulator use.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};
use slp_hal::{JointLimits, JointVec, N_JOINTS};

/// The URDF shipped with slp: the standard LWA3 with a spherical pusher (`assets/lwa3.urdf`).
pub const LWA3_URDF: &str = include_str!("../../assets/lwa3.urdf");

/// Errors loading a robot description. Each names the URDF element at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The file could not be read.
    #[error("cannot read URDF {path}: {message}")]
    Read {
        /// The path given.
        path: String,
        /// The OS error.
        message: String,
    },
    /// The XML is malformed or does not follow the URDF schema.
    #[error("malformed URDF: {message}")]
    Parse {
        /// urdf-rs's description of the problem.
        message: String,
    },
    /// A joint names a link that the file does not define.
    #[error("joint '{joint}' names {role} link '{link}', which is not defined")]
    UnknownLink {
        /// The joint.
        joint: String,
        /// "parent" or "child".
        role: &'static str,
        /// The missing link.
        link: String,
    },
    /// Two links or two joints share a name.
    #[error("the name '{name}' is used by more than one {element}")]
    DuplicateName {
        /// "link" or "joint".
        element: &'static str,
        /// The repeated name.
        name: String,
    },
    /// The joint graph is not a tree: a link has two parents, or joints form a cycle.
    #[error("kinematic loop: link '{link}' is reached by more than one path (joints '{joints}')")]
    Loop {
        /// The link reached twice.
        link: String,
        /// The joints involved, comma separated.
        joints: String,
    },
    /// The tree has no root, or several.
    #[error("the URDF must have exactly one root link, found {found}: {roots}")]
    Roots {
        /// How many roots.
        found: usize,
        /// Their names.
        roots: String,
    },
    /// A link has more than one child joint: the arm must be a serial chain.
    #[error("link '{link}' branches into joints {joints}; slp needs a serial chain")]
    Branch {
        /// The branching link.
        link: String,
        /// Its child joints.
        joints: String,
    },
    /// A joint of the chain is not revolute.
    #[error(
        "joint '{joint}' is {joint_type}; the arm's joints must be revolute (only joints after the 7th revolute joint may be fixed)"
    )]
    NonRevolute {
        /// The joint.
        joint: String,
        /// Its type as written.
        joint_type: String,
    },
    /// The chain has the wrong number of revolute joints.
    #[error("the chain from '{base}' has {found} revolute joints; the LWA3 needs {expected}")]
    MissingJoint {
        /// The root link.
        base: String,
        /// How many revolute joints were found.
        found: usize,
        /// How many are needed (7).
        expected: usize,
    },
    /// A revolute joint has no usable `<limit>`.
    #[error("joint '{joint}' has no usable <limit>: {what}")]
    NoLimits {
        /// The joint.
        joint: String,
        /// What is wrong.
        what: String,
    },
    /// A joint's axis is zero or not finite.
    #[error("joint '{joint}' has an invalid <axis> {axis:?}")]
    BadAxis {
        /// The joint.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A number is NaN, infinite or out of its range (negative mass, ...).
    #[error("{element} '{name}': {what}")]
    BadValue {
        /// "link" or "joint".
        element: &'static str,
        /// The element's name.
        name: String,
        /// What is wrong.
        what: String,
    },
    /// The tip link has no `<sphere>` collision: there is no pusher.
    #[error("the tip link '{link}' has no <collision> with a <sphere>: no pusher is defined")]
    NoPusher {
        /// The tip link.
        link: String,
    },
}

/// Mass properties of one link.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkInertia {
    /// The link's name.
    pub name: String,
    /// Mass, kg.
    pub mass_kg: f64,
    /// The centre of mass frame in the link frame.
    pub t_link_com: Isometry3<f64>,
    /// Inertia tensor about the centre of mass, in the com frame's axes, kg m^2.
    pub inertia_kg_m2: Matrix3<f64>,
}

/// One revolute joint of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct JointModel {
    /// The joint's name.
    pub name: String,
    /// The joint frame at q = 0 in the parent link's frame (the URDF `<origin>`).
    pub t_parent_joint: Isometry3<f64>,
    /// The rotation axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
}

/// The pusher stem (a cylinder on the flange, below the sphere).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StemModel {
    /// The cylinder's centre frame in the pusher frame; its axis is local z.
    pub t_pusher_stem: Isometry3<f64>,
    /// Radius, m.
    pub radius_m: f64,
    /// Length, m.
    pub length_m: f64,
}

/// The spherical pusher on the flange.
#[derive(Debug, Clone, PartialEq)]
pub struct PusherModel {
    /// The pusher link's name.
    pub link: String,
    /// The sphere centre frame (the tool point) in the flange (last joint's child link) frame.
    pub t_flange_pusher: Isometry3<f64>,
    /// Sphere radius, m.
    pub radius_m: f64,
    /// Mass properties of the pusher link, in the pusher frame.
    pub inertia: LinkInertia,
    /// The stem, when the URDF gives one as a `<cylinder>` collision.
    pub stem: Option<StemModel>,
}

/// A validated serial 7-DOF arm with a spherical pusher.
///
/// # Frames
/// The root link's frame is the world (= robot base) frame. Link `i` (1-based) is the child of
/// joint `i`; `links[0]` is the base.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// The robot's name.
    pub name: String,
    /// The seven revolute joints, base to tip.
    pub joints: [JointModel; N_JOINTS],
    /// Mass properties of the base and the seven links.
    pub links: [LinkInertia; N_JOINTS + 1],
    /// The pusher.
    pub pusher: PusherModel,
    /// Joint limits from the `<limit>` elements.
    pub limits: JointLimits,
}

impl RobotModel {
    /// The built-in standard LWA3 ([`LWA3_URDF`]).
    ///
    /// # Errors
    /// Never for the shipped file (a test holds that); the `Result` is for symmetry.
    pub fn lwa3() -> Result<Self, ModelError> {
        Self::from_urdf_str(LWA3_URDF)
    }

    /// Loads and validates a URDF file.
    ///
    /// # Errors
    /// [`ModelError`] naming the element at fault.
    pub fn from_urdf_file(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_urdf_str(&text)
    }

    /// Parses and validates URDF text.
    ///
    /// # Errors
    /// [`ModelError`] naming the element at fault.
    pub fn from_urdf_str(text: &str) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse {
            message: e.to_string(),
        })?;
        build(&robot)
    }

    /// The same model with another pusher radius (scenarios may set it).
    ///
    /// # Errors
    /// [`ModelError::BadValue`] for a radius that is not positive and finite.
    pub fn with_pusher_radius(mut self, radius_m: f64) -> Result<Self, ModelError> {
        if !(radius_m.is_finite() && radius_m > 0.0) {
            return Err(ModelError::BadValue {
                element: "link",
                name: self.pusher.link.clone(),
                what: format!("pusher radius {radius_m} must be positive"),
            });
        }
        self.pusher.radius_m = radius_m;
        Ok(self)
    }

    /// Joint names, base to tip.
    #[must_use]
    pub fn joint_names(&self) -> [String; N_JOINTS] {
        core::array::from_fn(|i| self.joints[i].name.clone())
    }
}

fn isometry(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [r, p, yaw] = pose.rpy.0;
    // URDF rpy: fixed axes X, then Y, then Z: R = Rz(yaw) Ry(p) Rx(r), which is nalgebra's
    // from_euler_angles(roll, pitch, yaw).
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

fn finite_pose(pose: &urdf_rs::Pose) -> bool {
    pose.xyz
        .0
        .iter()
        .chain(pose.rpy.0.iter())
        .all(|v| v.is_finite())
}

/// Farthest a frame of the description may lie from its parent, m. An arm's links are metres
/// long at most: a larger offset is a length in the wrong unit (millimetres) or garbage, and
/// offsets near the range of `f64` add up to infinities in the kinematics.
const MAX_OFFSET_M: f64 = 10.0;

/// What is wrong with an `<origin>`, if anything: a number that is not finite, or an offset
/// beyond [`MAX_OFFSET_M`].
fn origin_problem(pose: &urdf_rs::Pose) -> Option<String> {
    if !finite_pose(pose) {
        return Some("origin must be finite".into());
    }
    let far = pose.xyz.0.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    (far > MAX_OFFSET_M).then(|| {
        format!(
            "origin {:?} is more than {MAX_OFFSET_M} m from its parent (a length in millimetres?)",
            pose.xyz.0
        )
    })
}

fn inertia(link: &urdf_rs::Link) -> Result<LinkInertia, ModelError> {
    let bad = |what: String| ModelError::BadValue {
        element: "link",
        name: link.name.clone(),
        what,
    };
    let i = &link.inertial;
    let m = i.mass.value;
    if !(m.is_finite() && m >= 0.0) {
        return Err(bad(format!("mass {m} must be finite and non-negative")));
    }
    let t = &i.inertia;
    let tensor = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    if tensor.iter().any(|v| !v.is_finite()) || !finite_pose(&i.origin) {
        return Err(bad("inertial values must be finite".into()));
    }
    if let Some(what) = origin_problem(&i.origin) {
        return Err(bad(format!("inertial {what}")));
    }
    if t.ixx < 0.0 || t.iyy < 0.0 || t.izz < 0.0 {
        return Err(bad(
            "principal moments of inertia must be non-negative".into()
        ));
    }
    Ok(LinkInertia {
        name: link.name.clone(),
        mass_kg: m,
        t_link_com: isometry(&i.origin),
        inertia_kg_m2: tensor,
    })
}

fn joint_type_name(t: &urdf_rs::JointType) -> &'static str {
    match t {
        urdf_rs::JointType::Revolute => "revolute",
        urdf_rs::JointType::Continuous => "continuous",
        urdf_rs::JointType::Prismatic => "prismatic",
        urdf_rs::JointType::Fixed => "fixed",
        urdf_rs::JointType::Floating => "floating",
        urdf_rs::JointType::Planar => "planar",
        urdf_rs::JointType::Spherical => "spherical",
    }
}

/// The joint graph of a URDF, indexed by link name.
struct Graph<'a> {
    links: HashMap<&'a str, &'a urdf_rs::Link>,
    parent_of: HashMap<&'a str, &'a urdf_rs::Joint>,
    children_of: HashMap<&'a str, Vec<&'a urdf_rs::Joint>>,
}

/// The serial chain from the root link to the tip.
struct Chain<'a> {
    /// The revolute joints, base to tip.
    revolute: Vec<&'a urdf_rs::Joint>,
    /// The fixed joints after the last revolute joint, in order.
    tip_fixed: Vec<&'a urdf_rs::Joint>,
    /// The last link of the chain, which carries the pusher.
    tip: &'a str,
}

fn build(robot: &urdf_rs::Robot) -> Result<RobotModel, ModelError> {
    let graph = index_graph(robot)?;
    let base = find_root(robot, &graph.parent_of)?;
    let chain = walk_chain(base, &graph.children_of)?;
    // Every link must be on the chain: a stray link is a second root and was caught above.
    let (limits, joints) = joint_models(&chain.revolute)?;
    let mut link_inertias = Vec::with_capacity(N_JOINTS + 1);
    link_inertias.push(inertia(graph.links[base])?);
    for j in &chain.revolute {
        link_inertias.push(inertia(graph.links[j.child.link.as_str()])?);
    }
    let pusher = pusher(&chain, graph.links[chain.tip])?;

    let missing = || ModelError::MissingJoint {
        base: base.to_string(),
        found: 0,
        expected: N_JOINTS,
    };
    let joints: [JointModel; N_JOINTS] = joints.try_into().map_err(|_| missing())?;
    let links_arr: [LinkInertia; N_JOINTS + 1] = link_inertias.try_into().map_err(|_| missing())?;
    Ok(RobotModel {
        name: robot.name.clone(),
        joints,
        links: links_arr,
        pusher,
        limits,
    })
}

/// Indexes links and joints by name, checking in file order that names are unique, that every
/// joint names defined links, and that no link has two parents.
fn index_graph(robot: &urdf_rs::Robot) -> Result<Graph<'_>, ModelError> {
    let mut links: HashMap<&str, &urdf_rs::Link> = HashMap::new();
    for l in &robot.links {
        if links.insert(l.name.as_str(), l).is_some() {
            return Err(ModelError::DuplicateName {
                element: "link",
                name: l.name.clone(),
            });
        }
    }
    let mut joint_names = HashSet::new();
    let mut parent_of: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    let mut children_of: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    for j in &robot.joints {
        if !joint_names.insert(j.name.as_str()) {
            return Err(ModelError::DuplicateName {
                element: "joint",
                name: j.name.clone(),
            });
        }
        for (role, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !links.contains_key(link.as_str()) {
                return Err(ModelError::UnknownLink {
                    joint: j.name.clone(),
                    role,
                    link: link.clone(),
                });
            }
        }
        if let Some(other) = parent_of.insert(j.child.link.as_str(), j) {
            return Err(ModelError::Loop {
                link: j.child.link.clone(),
                joints: format!("{}, {}", other.name, j.name),
            });
        }
        children_of
            .entry(j.parent.link.as_str())
            .or_default()
            .push(j);
    }
    Ok(Graph {
        links,
        parent_of,
        children_of,
    })
}

/// The one link without a parent joint.
fn find_root<'a>(
    robot: &'a urdf_rs::Robot,
    parent_of: &HashMap<&str, &urdf_rs::Joint>,
) -> Result<&'a str, ModelError> {
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|n| !parent_of.contains_key(n))
        .collect();
    if roots.len() != 1 {
        // With every link having at most one parent, no root means a cycle.
        if roots.is_empty()
            && let Some(j) = robot.joints.first()
        {
            return Err(ModelError::Loop {
                link: j.child.link.clone(),
                joints: robot
                    .joints
                    .iter()
                    .map(|j| j.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        return Err(ModelError::Roots {
            found: roots.len(),
            roots: roots.join(", "),
        });
    }
    Ok(roots[0])
}

/// Walks the chain from the root: exactly `N_JOINTS` revolute joints, then only fixed joints,
/// with no branch.
fn walk_chain<'a>(
    base: &'a str,
    children_of: &HashMap<&'a str, Vec<&'a urdf_rs::Joint>>,
) -> Result<Chain<'a>, ModelError> {
    let mut chain: Vec<&urdf_rs::Joint> = Vec::new();
    let mut tip_fixed: Vec<&urdf_rs::Joint> = Vec::new();
    let mut link = base;
    let mut visited = HashSet::new();
    loop {
        if !visited.insert(link) {
            return Err(ModelError::Loop {
                link: link.to_string(),
                joints: String::new(),
            });
        }
        let kids = children_of.get(link).map(Vec::as_slice).unwrap_or(&[]);
        let next = match kids {
            [] => break,
            [j] => *j,
            many => {
                return Err(ModelError::Branch {
                    link: link.to_string(),
                    joints: many
                        .iter()
                        .map(|j| j.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
        };
        match next.joint_type {
            urdf_rs::JointType::Revolute if tip_fixed.is_empty() && chain.len() < N_JOINTS => {
                chain.push(next);
            }
            urdf_rs::JointType::Fixed if chain.len() == N_JOINTS => tip_fixed.push(next),
            urdf_rs::JointType::Revolute if chain.len() >= N_JOINTS => {
                return Err(ModelError::MissingJoint {
                    base: base.to_string(),
                    found: chain.len() + 1,
                    expected: N_JOINTS,
                });
            }
            _ => {
                return Err(ModelError::NonRevolute {
                    joint: next.name.clone(),
                    joint_type: joint_type_name(&next.joint_type).to_string(),
                });
            }
        }
        link = next.child.link.as_str();
    }
    if chain.len() != N_JOINTS {
        return Err(ModelError::MissingJoint {
            base: base.to_string(),
            found: chain.len(),
            expected: N_JOINTS,
        });
    }
    Ok(Chain {
        revolute: chain,
        tip_fixed,
        tip: link,
    })
}

/// The chain's joint models and limits, checked joint by joint in chain order (each joint's
/// `<limit>`, then its axis, then its origin).
fn joint_models(chain: &[&urdf_rs::Joint]) -> Result<(JointLimits, Vec<JointModel>), ModelError> {
    let mut limits = JointLimits {
        pos_min_rad: JointVec::zeros(),
        pos_max_rad: JointVec::zeros(),
        vel_max_rad_s: JointVec::zeros(),
        effort_max_nm: JointVec::zeros(),
    };
    let mut joints = Vec::with_capacity(N_JOINTS);
    for (i, j) in chain.iter().enumerate() {
        let l = joint_limit(j)?;
        limits.pos_min_rad[i] = l.lower;
        limits.pos_max_rad[i] = l.upper;
        limits.vel_max_rad_s[i] = l.velocity;
        limits.effort_max_nm[i] = l.effort;
        joints.push(joint_model(j)?);
    }
    Ok((limits, joints))
}

/// A revolute joint's `<limit>`: finite bounds with lower < upper, positive velocity and effort.
fn joint_limit(j: &urdf_rs::Joint) -> Result<&urdf_rs::JointLimit, ModelError> {
    let l = &j.limit;
    let no = |what: String| ModelError::NoLimits {
        joint: j.name.clone(),
        what,
    };
    if !(l.lower.is_finite() && l.upper.is_finite() && l.lower < l.upper) {
        return Err(no(format!(
            "lower {} and upper {} must be finite with lower < upper (is <limit> missing?)",
            l.lower, l.upper
        )));
    }
    if !(l.velocity.is_finite() && l.velocity > 0.0) {
        return Err(no(format!("velocity {} must be positive", l.velocity)));
    }
    if !(l.effort.is_finite() && l.effort > 0.0) {
        return Err(no(format!("effort {} must be positive", l.effort)));
    }
    Ok(l)
}

/// A revolute joint's frame and axis: the axis non-zero and finite, then the origin finite.
fn joint_model(j: &urdf_rs::Joint) -> Result<JointModel, ModelError> {
    let axis = j.axis.xyz.0;
    let v = Vector3::from(axis);
    if !v.iter().all(|c| c.is_finite()) || v.norm() < 1e-9 {
        return Err(ModelError::BadAxis {
            joint: j.name.clone(),
            axis,
        });
    }
    Ok(JointModel {
        name: j.name.clone(),
        t_parent_joint: joint_origin(j)?,
        axis: Unit::new_normalize(v),
    })
}

/// A joint's `<origin>`, which must be finite and within [`MAX_OFFSET_M`].
fn joint_origin(j: &urdf_rs::Joint) -> Result<Isometry3<f64>, ModelError> {
    if let Some(what) = origin_problem(&j.origin) {
        return Err(ModelError::BadValue {
            element: "joint",
            name: j.name.clone(),
            what,
        });
    }
    Ok(isometry(&j.origin))
}

/// The pusher: the tip link (after any fixed joints) with a sphere collision, and the first
/// cylinder collision as its stem.
fn pusher(chain: &Chain<'_>, tip: &urdf_rs::Link) -> Result<PusherModel, ModelError> {
    let mut t_flange_tip = Isometry3::identity();
    for j in &chain.tip_fixed {
        t_flange_tip *= joint_origin(j)?;
    }
    let mut sphere = None;
    let mut stem = None;
    let bad = |what: String| ModelError::BadValue {
        element: "link",
        name: chain.tip.to_string(),
        what,
    };
    for c in &tip.collision {
        let shape = match c.geometry {
            urdf_rs::Geometry::Sphere { .. } if sphere.is_none() => "pusher sphere",
            urdf_rs::Geometry::Cylinder { .. } if stem.is_none() => "pusher stem",
            _ => continue,
        };
        if let Some(what) = origin_problem(&c.origin) {
            return Err(bad(format!("{shape} {what}")));
        }
        match c.geometry {
            urdf_rs::Geometry::Sphere { radius } => {
                sphere = Some((isometry(&c.origin), radius));
            }
            urdf_rs::Geometry::Cylinder { radius, length } => {
                if !(radius.is_finite() && radius > 0.0 && length.is_finite() && length > 0.0) {
                    return Err(bad(format!(
                        "pusher stem radius {radius} and length {length} must be positive"
                    )));
                }
                stem = Some(StemModel {
                    t_pusher_stem: isometry(&c.origin),
                    radius_m: radius,
                    length_m: length,
                });
            }
            _ => {}
        }
    }
    let Some((t_tip_sphere, radius_m)) = sphere else {
        return Err(ModelError::NoPusher {
            link: chain.tip.to_string(),
        });
    };
    if !(radius_m.is_finite() && radius_m > 0.0) {
        return Err(bad(format!(
            "pusher sphere radius {radius_m} must be positive"
        )));
    }
    // Express the stem relative to the sphere centre, which is the tool point.
    let stem = stem.map(|s| StemModel {
        t_pusher_stem: t_tip_sphere.inverse() * s.t_pusher_stem,
        ..s
    });
    let mut pusher_inertia = inertia(tip)?;
    pusher_inertia.t_link_com = t_tip_sphere.inverse() * pusher_inertia.t_link_com;
    Ok(PusherModel {
        link: chain.tip.to_string(),
        t_flange_pusher: t_flange_tip * t_tip_sphere,
        radius_m,
        inertia: pusher_inertia,
        stem,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn shipped_lwa3_loads_with_the_documented_numbers() {
        let m = RobotModel::lwa3().unwrap();
        assert_eq!(m.joints[0].name, "arm_1_joint");
        assert!((m.joints[0].t_parent_joint.translation.z - 0.300).abs() < 1e-12);
        assert!((m.joints[2].t_parent_joint.translation.y + 0.328).abs() < 1e-12);
        assert!((m.joints[4].t_parent_joint.translation.y + 0.2765).abs() < 1e-12);
        assert!((m.joints[6].t_parent_joint.translation.y + 0.237448).abs() < 1e-12);
        assert_eq!(m.limits.effort_max_nm[6], 9.6);
        assert_eq!(m.limits.pos_max_rad[1], 1.97);
        assert_eq!(m.pusher.radius_m, 0.015);
        assert!((m.pusher.t_flange_pusher.translation.z - 0.12).abs() < 1e-12);
        assert!(m.pusher.stem.is_some());
        assert_eq!(m.links[7].mass_kg, 1.12);
    }

    fn mutate(from: &str, to: &str) -> Result<RobotModel, ModelError> {
        assert!(LWA3_URDF.contains(from), "test fixture out of date: {from}");
        RobotModel::from_urdf_str(&LWA3_URDF.replacen(from, to, 1))
    }

    #[test]
    fn malformed_xml_is_a_parse_error() {
        let e = RobotModel::from_urdf_str("<robot name='x'><link name='a'>").unwrap_err();
        assert!(matches!(e, ModelError::Parse { .. }), "{e}");
        assert!(e.to_string().starts_with("malformed URDF"));
    }

    #[test]
    fn garbage_text_is_a_parse_error() {
        for text in ["", "not XML at all", "\u{1}\u{2}\u{3}", "<robot"] {
            let e = RobotModel::from_urdf_str(text).unwrap_err();
            assert!(matches!(e, ModelError::Parse { .. }), "{text:?}: {e}");
            assert!(e.to_string().starts_with("malformed URDF"), "{text:?}: {e}");
        }
        // Well-formed XML that describes no robot: no links, so no root.
        let e = RobotModel::from_urdf_str("<html><body/></html>").unwrap_err();
        assert!(
            e.to_string().contains("exactly one root link, found 0"),
            "{e}"
        );
    }

    #[test]
    fn missing_joint_is_named() {
        // Cut the chain after joint 5: joint 6 goes, so link 6 becomes a second root.
        let start = LWA3_URDF.find("<joint name=\"arm_6_joint\"").unwrap();
        let end = start + LWA3_URDF[start..].find("</joint>").unwrap() + "</joint>".len();
        let text = format!("{}{}", &LWA3_URDF[..start], &LWA3_URDF[end..]);
        let e = RobotModel::from_urdf_str(&text).unwrap_err();
        assert!(e.to_string().contains("arm_6_link"), "{e}");
        // Drop joint 7 and links after it: too few revolute joints.
        let start = LWA3_URDF.find("<joint name=\"arm_7_joint\"").unwrap();
        let end = LWA3_URDF.find("</robot>").unwrap();
        let text = format!("{}</robot>", &LWA3_URDF[..start]);
        let _ = end;
        let e = RobotModel::from_urdf_str(&text).unwrap_err();
        assert_eq!(
            e,
            ModelError::MissingJoint {
                base: "base_link".into(),
                found: 6,
                expected: 7
            }
        );
    }

    #[test]
    fn non_revolute_joint_is_named() {
        let e = mutate(
            "<joint name=\"arm_3_joint\" type=\"revolute\">",
            "<joint name=\"arm_3_joint\" type=\"prismatic\">",
        )
        .unwrap_err();
        assert_eq!(
            e,
            ModelError::NonRevolute {
                joint: "arm_3_joint".into(),
                joint_type: "prismatic".into()
            }
        );
        assert!(e.to_string().contains("arm_3_joint"));
    }

    #[test]
    fn missing_limits_are_named() {
        let e = mutate(
            "<limit lower=\"-1.97\" upper=\"1.97\" velocity=\"2.0\" effort=\"176\"/>",
            "",
        )
        .unwrap_err();
        assert!(
            matches!(&e, ModelError::NoLimits { joint, .. } if joint == "arm_4_joint"),
            "{e}"
        );
        let e = mutate(
            "velocity=\"2.0\" effort=\"20.1\"",
            "velocity=\"0\" effort=\"20.1\"",
        )
        .unwrap_err();
        assert!(
            matches!(&e, ModelError::NoLimits { joint, .. } if joint == "arm_6_joint"),
            "{e}"
        );
    }

    #[test]
    fn a_loop_is_named() {
        // Re-parent the base under link 7: every link then has a parent and the graph is a cycle.
        let text = LWA3_URDF.replacen(
            "</robot>",
            "<joint name=\"loop_joint\" type=\"fixed\"><parent link=\"arm_7_link\"/><child link=\"base_link\"/></joint></robot>",
            1,
        );
        let e = RobotModel::from_urdf_str(&text).unwrap_err();
        assert!(matches!(e, ModelError::Loop { .. }), "{e}");
        // A link with two parents.
        let text = LWA3_URDF.replacen(
            "</robot>",
            "<joint name=\"second_parent\" type=\"fixed\"><parent link=\"arm_1_link\"/><child link=\"arm_4_link\"/></joint></robot>",
            1,
        );
        let e = RobotModel::from_urdf_str(&text).unwrap_err();
        assert!(
            matches!(&e, ModelError::Loop { link, joints } if link == "arm_4_link" && joints.contains("second_parent")),
            "{e}"
        );
    }

    #[test]
    fn unknown_link_and_missing_pusher_are_named() {
        let e = mutate("<child link=\"arm_5_link\"/>", "<child link=\"nowhere\"/>").unwrap_err();
        assert_eq!(
            e,
            ModelError::UnknownLink {
                joint: "arm_5_joint".into(),
                role: "child",
                link: "nowhere".into()
            }
        );
        let e = mutate(
            "<geometry><sphere radius=\"0.015\"/></geometry>",
            "<geometry><box size=\"0.01 0.01 0.01\"/></geometry>",
        )
        .unwrap_err();
        assert_eq!(
            e,
            ModelError::NoPusher {
                link: "pusher_link".into()
            }
        );
    }

    #[test]
    fn bad_numbers_are_named() {
        let e = mutate("<mass value=\"4.21\"/>", "<mass value=\"-4.21\"/>").unwrap_err();
        assert!(
            matches!(&e, ModelError::BadValue { name, .. } if name == "arm_3_link"),
            "{e}"
        );
        let e = RobotModel::lwa3()
            .unwrap()
            .with_pusher_radius(f64::NAN)
            .unwrap_err();
        assert!(matches!(e, ModelError::BadValue { .. }));
    }

    #[test]
    fn a_pusher_at_a_non_finite_origin_is_refused() {
        let sphere = "<origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n      <geometry><sphere";
        let stem = "<origin xyz=\"0 0 -0.06\" rpy=\"0 0 0\"/>";
        for (from, to, says) in [
            (
                sphere,
                sphere.replace("xyz=\"0 0 0\"", "xyz=\"inf 0 0\""),
                "pusher sphere",
            ),
            (
                sphere,
                sphere.replace("rpy=\"0 0 0\"", "rpy=\"NaN 0 0\""),
                "pusher sphere",
            ),
            (stem, stem.replace("-0.06", "NaN"), "pusher stem"),
        ] {
            let e = mutate(from, &to).unwrap_err();
            assert!(
                matches!(&e, ModelError::BadValue { name, .. } if name == "pusher_link"),
                "{e}"
            );
            let msg = e.to_string();
            assert!(
                msg.contains(says) && msg.contains("must be finite"),
                "{msg}"
            );
        }
    }

    #[test]
    fn a_pusher_stem_without_a_size_is_refused() {
        for size in [
            "radius=\"-1\" length=\"0.09\"",
            "radius=\"0.006\" length=\"NaN\"",
        ] {
            let e = mutate("radius=\"0.006\" length=\"0.09\"", size).unwrap_err();
            assert!(e.to_string().contains("pusher stem radius"), "{e}");
        }
    }

    #[test]
    fn an_origin_farther_than_ten_metres_is_refused() {
        // Finite offsets near f64's range made the pusher's position infinite; 300 is a length
        // in millimetres.
        for far in ["1e308", "300"] {
            let e = mutate("xyz=\"0 0 0.300\"", &format!("xyz=\"0 0 {far}\"")).unwrap_err();
            let msg = e.to_string();
            assert!(
                matches!(
                    &e,
                    ModelError::BadValue {
                        element: "joint",
                        ..
                    }
                ) && msg.contains("more than 10 m"),
                "{msg}"
            );
        }
        let e = mutate("<origin xyz=\"0 0 -0.06\"", "<origin xyz=\"0 0 -60\"").unwrap_err();
        assert!(e.to_string().contains("pusher stem origin"), "{e}");
        // Ten metres is still an arm's (if a large one).
        let big = "<origin xyz=\"0 0 10\" rpy=\"0 0 0\"/>\n      <geometry><sphere";
        let sphere = "<origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n      <geometry><sphere";
        assert!(mutate(sphere, big).is_ok());
    }
}
