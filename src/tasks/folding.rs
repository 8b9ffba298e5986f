//! Folding (Im2Flow2Act): fold the cloth, one corner onto the opposite one.
//! Ranges: the cloth's centre x in [0.32, 0.44], y in [0.10, 0.30], yaw
//! within +-pi/8. The initial condition names `cloth` (its centre; z is
//! ignored) and `cloth_axis` (the horizontal direction of its grid's x
//! edge, from corner cloth_0; need not be unit length).
//!
//! genflow's measurable success ([`ClothGauge::folded`]): the grasped corner
//! (cloth_0) within 0.04 m (xy) of the opposite corner (cloth_48), the
//! cloth's footprint (the area of the convex hull of its vertices, seen
//! from above) at most 70% of the flat cloth's (a diagonal fold halves it),
//! and the corner released.

use nalgebra::{Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::FRAC_PI_8;
use std::path::PathBuf;

use super::expert::{dist, dist_xy, Expert, ExpertNoise, Waypoint};
use super::{asset, Domain, Init, Phase, Task, TaskSpec};
use crate::robots::{Robot, RobotKind};
use crate::sim::{SimError, World};

pub const SPEC: TaskSpec = TaskSpec {
    name: "folding",
    domain: Domain::Im2Flow2Act,
    robots: &[RobotKind::Sphere, RobotKind::Ur5],
    description: "Fold the cloth.",
    max_steps: 100,
    scene,
    build,
};

pub const GRID: usize = 7;
pub const SUCCESS_CORNER_DISTANCE: f64 = 0.04;
pub const SUCCESS_FOOTPRINT: f64 = 0.7;

fn scene(robot: RobotKind) -> PathBuf {
    asset(&format!("scenes/folding_{}.xml", robot.name()))
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let gauge = ClothGauge::new(world)?;
    let m = world.model();
    let vertices = (0..GRID * GRID)
        .map(|i| {
            let b = world.body_id(&format!("cloth_{i}"))?;
            let j = m.body_jntadr()[b];
            if j < 0 || m.body_jntnum()[b] != 3 {
                return Err(SimError::UnknownName { kind: "three slide joints of flex vertex body", name: format!("cloth_{i}") });
            }
            Ok((m.body_pos()[b], world.joint_qpos_addr(j as usize)))
        })
        .collect::<Result<Vec<_>, SimError>>()?;
    let tab = world.body_id("corner_tab")?;
    let flat_centre = {
        let s = vertices.iter().fold([0.0; 3], |a, (p, _)| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
        let n = vertices.len() as f64;
        [s[0] / n, s[1] / n, s[2] / n]
    };
    Ok(Box::new(Folding {
        tab,
        tab_rest: m.body_pos()[tab],
        tab_qpos: world.joint_qpos_addr(world.joint_id("corner_tab_free")?),
        vertices,
        flat_centre,
        gauge,
        objects: vec![tab],
    }))
}

/// Measures the cloth on any scene with the folding objects.
pub struct ClothGauge {
    vertices: Vec<usize>,
    /// Footprint of the flat cloth, m^2.
    flat_area: f64,
}

impl ClothGauge {
    pub fn new(world: &World) -> Result<Self, SimError> {
        let vertices = (0..GRID * GRID).map(|i| world.body_id(&format!("cloth_{i}"))).collect::<Result<Vec<_>, _>>()?;
        let rest: Vec<[f64; 2]> = vertices.iter().map(|&b| { let p = world.model().body_pos()[b]; [p[0], p[1]] }).collect();
        Ok(Self { vertices, flat_area: hull_area(&rest) })
    }

    /// The grasped corner (cloth_0) and the opposite one (cloth_48).
    pub fn corners(&self, world: &World) -> ([f64; 3], [f64; 3]) {
        (world.body_pos(self.vertices[0]), world.body_pos(self.vertices[GRID * GRID - 1]))
    }

    /// Horizontal distance between the two corners.
    pub fn corner_distance(&self, world: &World) -> f64 {
        let (a, c) = self.corners(world);
        dist_xy(a, c)
    }

    /// The cloth's footprint now over the flat cloth's (area of the convex
    /// hull of the vertices, seen from above).
    pub fn footprint(&self, world: &World) -> f64 {
        let pts: Vec<[f64; 2]> = self.vertices.iter().map(|&b| { let p = world.body_pos(b); [p[0], p[1]] }).collect();
        hull_area(&pts) / self.flat_area
    }

    /// The success measure, less the release (module doc).
    pub fn folded(&self, world: &World) -> bool {
        self.corner_distance(world) < SUCCESS_CORNER_DISTANCE && self.footprint(world) <= SUCCESS_FOOTPRINT
    }
}

/// Area of the convex hull of points in the plane (monotone chain).
pub fn hull_area(points: &[[f64; 2]]) -> f64 {
    let mut p: Vec<[f64; 2]> = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return 0.0;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f64; 2]> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    let n = hull.len();
    (0..n).map(|i| { let (a, b) = (hull[i], hull[(i + 1) % n]); a[0] * b[1] - b[0] * a[1] }).sum::<f64>().abs() / 2.0
}

pub struct Folding {
    tab: usize,
    tab_rest: [f64; 3],
    tab_qpos: usize,
    /// (rest position, first slide qpos address) per vertex.
    vertices: Vec<([f64; 3], usize)>,
    flat_centre: [f64; 3],
    gauge: ClothGauge,
    objects: Vec<usize>,
}

impl Task for Folding {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        let yaw: f64 = rng.random_range(-FRAC_PI_8..FRAC_PI_8);
        let cloth = [rng.random_range(0.32..0.44), rng.random_range(0.10..0.30), 0.0];
        Init::of([("cloth", cloth), ("cloth_axis", [yaw.cos(), yaw.sin(), 0.0])])
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let [x, y, _] = init.get("cloth")?;
        let a = init.get("cloth_axis")?;
        let norm = (a[0] * a[0] + a[1] * a[1]).sqrt();
        if !norm.is_finite() || norm < 1e-6 || a[2].abs() > 1e-6 * norm.max(1.0) {
            return Err(SimError::BadState(format!("positions.cloth_axis: {a:?} is not a horizontal, non-zero direction")));
        }
        let yaw = a[1].atan2(a[0]);
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let c0 = Vector3::from(self.flat_centre);
        let place = |p: [f64; 3]| -> Vector3<f64> {
            let local = Vector3::from(p) - c0;
            Vector3::new(x, y, c0.z) + rot * local
        };
        let q = world.data_mut().qpos_mut();
        for &(rest, a) in &self.vertices {
            let d = place(rest) - Vector3::from(rest);
            q[a..a + 3].copy_from_slice(d.as_slice());
        }
        let tab = place(self.tab_rest);
        let r = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        q[self.tab_qpos..self.tab_qpos + 3].copy_from_slice(tab.as_slice());
        q[self.tab_qpos + 3..self.tab_qpos + 7].copy_from_slice(&[r.w, r.i, r.j, r.k]);
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some(super::TABLETOP_TOOL_START)
    }

    fn object_bodies(&self) -> &[usize] {
        &self.objects
    }

    fn phase(&self, world: &World, robot: &dyn Robot) -> Phase {
        let ee: [f64; 3] = robot.ee_pose(world).position.into();
        let grasped = robot.is_grasping(world, self.tab);
        Phase { d_grip: dist(ee, world.body_pos(self.tab)), subgoal: grasped, success: !grasped && self.gauge.folded(world) }
    }

    fn expert(&self, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(FoldingExpert::new(self, robot, noise, seed))
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Above,
    Descend,
    Close(usize),
    /// Up and over, toward the opposite corner (waypoint index).
    Fold(usize),
    Release(usize),
    Retreat,
}

/// Above the tab, down, grasp, then along an arc that lifts the corner and
/// lays it on the opposite corner, release, up.
struct FoldingExpert {
    robot: RobotKind,
    tab: usize,
    far: usize,
    stage: Stage,
    path: Waypoint,
    offset: [f64; 2],
    /// Tool position relative to the tab when it took it.
    hold: Option<[f64; 3]>,
    /// Where the fold ends, fixed when the grasp takes (the far corner then).
    goal: [f64; 3],
    start: [f64; 3],
}

const HOVER: f64 = 0.12;
const CLOSE_STEPS: usize = 4;

impl FoldingExpert {
    fn new(task: &Folding, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Self {
        let mut path = Waypoint::new(0.03, noise, seed);
        let o = path.draw_offset();
        Self {
            robot,
            tab: task.tab,
            far: task.gauge.vertices[GRID * GRID - 1],
            stage: Stage::Above,
            path,
            offset: [o[0] * 0.2, o[1] * 0.2],
            hold: None,
            goal: [0.0; 3],
            start: [0.0; 3],
        }
    }

    fn grasp_z(&self) -> f64 {
        match self.robot {
            RobotKind::Sphere => 0.024 + 0.03 - 0.002,
            _ => 0.03,
        }
    }
}

impl Expert for FoldingExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let pose = robot.ee_pose(world);
        let ee: [f64; 3] = pose.position.into();
        let ur5 = self.robot == RobotKind::Ur5;
        let rotation = crate::robots::ur5_start_rotation();
        let tab = world.body_pos(self.tab);
        let grasped = robot.is_grasping(world, self.tab) || self.hold.is_some_and(|h| dist([ee[0] - h[0], ee[1] - h[1], ee[2] - h[2]], tab) < 0.012);
        let over = [tab[0] + self.offset[0], tab[1] + self.offset[1]];
        let (target, close) = loop {
            match self.stage {
                Stage::Above => {
                    let t = [over[0], over[1], HOVER];
                    if dist_xy(ee, t) < 0.005 && (ee[2] - HOVER).abs() < 0.03 {
                        self.stage = Stage::Descend;
                        continue;
                    }
                    break (t, false);
                }
                Stage::Descend => {
                    let t = [over[0], over[1], self.grasp_z()];
                    if dist_xy(ee, t) > 0.012 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if (ee[2] - t[2]).abs() < 0.005 {
                        self.stage = Stage::Close(0);
                        continue;
                    }
                    break (t, false);
                }
                Stage::Close(n) => {
                    if n >= CLOSE_STEPS {
                        if grasped {
                            self.hold = Some([ee[0] - tab[0], ee[1] - tab[1], ee[2] - tab[2]]);
                            let far = world.body_pos(self.far);
                            self.goal = [far[0], far[1], tab[2]];
                            self.start = tab;
                            self.stage = Stage::Fold(0);
                        } else {
                            self.stage = Stage::Above;
                        }
                        continue;
                    }
                    self.stage = Stage::Close(n + 1);
                    break ([over[0], over[1], self.grasp_z()], true);
                }
                Stage::Fold(k) => {
                    if !grasped {
                        self.hold = None;
                        self.stage = Stage::Retreat;
                        continue;
                    }
                    // An arc over the cloth: the tab rises to 0.1 m half way
                    // and comes down a little short of the far corner.
                    const STEPS: usize = 6;
                    let f = ((k + 1) as f64 / STEPS as f64).min(1.0);
                    let short = 0.012;
                    let d = [self.goal[0] - self.start[0], self.goal[1] - self.start[1]];
                    let len = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-9);
                    let end = [self.goal[0] - d[0] / len * short, self.goal[1] - d[1] / len * short];
                    let p = [self.start[0] + f * (end[0] - self.start[0]), self.start[1] + f * (end[1] - self.start[1]), self.start[2] + 0.1 * (std::f64::consts::PI * f).sin() + 0.01];
                    let h = self.hold.unwrap_or([0.0; 3]);
                    let t = [p[0] + h[0], p[1] + h[1], p[2] + h[2]];
                    if dist(tab, p) < 0.02 || dist(ee, t) < 0.01 {
                        if k + 1 >= STEPS {
                            self.stage = Stage::Release(0);
                        } else {
                            self.stage = Stage::Fold(k + 1);
                        }
                    }
                    break (t, true);
                }
                Stage::Release(n) => {
                    self.hold = None;
                    if n >= CLOSE_STEPS {
                        self.stage = Stage::Retreat;
                        continue;
                    }
                    self.stage = Stage::Release(n + 1);
                    break (ee, false);
                }
                Stage::Retreat => break ([ee[0], ee[1], HOVER], false),
            }
        };
        tracing::debug!(stage = ?self.stage, ?ee, ?tab, grasped, "folding expert");
        let rot = ur5.then_some((rotation, pose.rotation));
        let command = self.path.toward(ee, target, close, rot);
        robot.action_for(&command)
    }
}
