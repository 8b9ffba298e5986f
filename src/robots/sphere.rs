//! The floating sphere hand: xyz position control, grasp by weld.

use nalgebra::{UnitQuaternion, Vector3};

use super::{clip_action, subtree, EeCommand, Pose, Robot, RobotKind};
use crate::sim::{MjtObjBase, SimError, World};

/// Largest hand displacement per control period, metres (action 1.0).
pub const MAX_STEP: f64 = 0.03;
/// Control period, seconds.
pub const CONTROL_PERIOD: f64 = 0.1;

pub struct Sphere {
    qpos: [usize; 3],
    qvel: [usize; 3],
    actuators: [usize; 3],
    low: [f64; 3],
    high: [f64; 3],
    hand: usize,
    hand_geom: usize,
    /// (equality id, object body) for every graspable object.
    welds: Vec<(usize, usize)>,
    bodies: Vec<usize>,
    target: [f64; 3],
    grasp_on: bool,
    grasped: Option<usize>,
}

impl Sphere {
    pub fn new(world: &World) -> Result<Self, SimError> {
        let mut qpos = [0; 3];
        let mut qvel = [0; 3];
        let mut actuators = [0; 3];
        let mut low = [0.0; 3];
        let mut high = [0.0; 3];
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            let j = world.joint_id(&format!("sphere_{axis}"))?;
            qpos[i] = world.joint_qpos_addr(j);
            qvel[i] = world.joint_dof_addr(j);
            actuators[i] = world.actuator_id(&format!("sphere_{axis}_act"))?;
            let r = world.model().jnt_range()[j];
            (low[i], high[i]) = (r[0], r[1]);
        }
        let hand = world.body_id("sphere_hand")?;
        let base = world.body_id("sphere_base")?;
        let m = world.model();
        let welds = (0..m.ffi().neq as usize)
            .filter(|&e| world.name_of(MjtObjBase::mjOBJ_EQUALITY, e).starts_with("sphere_grasp_"))
            .map(|e| (e, m.eq_obj2id()[e] as usize))
            .collect();
        Ok(Self {
            qpos,
            qvel,
            actuators,
            low,
            high,
            hand,
            hand_geom: world.geom_id("sphere_hand")?,
            welds,
            bodies: subtree(world, base),
            target: [0.0; 3],
            grasp_on: false,
            grasped: None,
        })
    }

    fn position(&self, world: &World) -> [f64; 3] {
        let q = world.data().qpos();
        [q[self.qpos[0]], q[self.qpos[1]], q[self.qpos[2]]]
    }

    fn set_weld(&mut self, world: &mut World, body: Option<usize>) {
        for &(eq, _) in &self.welds {
            world.data_mut().eq_active_mut()[eq] = false;
        }
        self.grasped = None;
        let Some(body) = body else { return };
        let Some(&(eq, _)) = self.welds.iter().find(|(_, b)| *b == body) else { return };
        // Hold the object where it is now: relative pose of body2 in body1's frame.
        let (ph, qh) = (world.body_pos(self.hand), world.body_rotation(self.hand));
        let po = world.body_pos(body);
        let rel_p = qh.inverse() * (Vector3::from(po) - Vector3::from(ph));
        let rel_q = qh.inverse() * world.body_rotation(body);
        let data = world.equality_data_mut(eq);
        data[0..3].fill(0.0);
        data[3..6].copy_from_slice(rel_p.as_slice());
        let q = rel_q.quaternion();
        data[6..10].copy_from_slice(&[q.w, q.i, q.j, q.k]);
        world.data_mut().eq_active_mut()[eq] = true;
        self.grasped = Some(body);
    }

    fn try_grasp(&mut self, world: &mut World) {
        if self.grasped.is_some() {
            return;
        }
        let touched = self.touched_bodies(world);
        if let Some(&body) = touched.iter().find(|b| self.welds.iter().any(|(_, w)| w == *b)) {
            self.set_weld(world, Some(body));
        }
    }
}

impl Robot for Sphere {
    fn kind(&self) -> RobotKind {
        RobotKind::Sphere
    }
    fn action_dim(&self) -> usize {
        4
    }
    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-1.0; 4], vec![1.0; 4])
    }
    fn action_names(&self) -> Vec<&'static str> {
        vec!["dx", "dy", "dz", "grasp"]
    }
    fn control_period(&self, _world: &World) -> f64 {
        CONTROL_PERIOD
    }

    fn reset(&mut self, world: &mut World, ee_start: Option<[f64; 3]>) -> Result<(), SimError> {
        let start = ee_start.unwrap_or([0.45, 0.0, 0.25]);
        self.set_weld(world, None);
        self.grasp_on = false;
        for i in 0..3 {
            let p = start[i].clamp(self.low[i], self.high[i]);
            world.data_mut().qpos_mut()[self.qpos[i]] = p;
            world.data_mut().qvel_mut()[self.qvel[i]] = 0.0;
            world.data_mut().ctrl_mut()[self.actuators[i]] = p;
            self.target[i] = p;
        }
        world.forward();
        Ok(())
    }

    fn apply_action(&mut self, world: &mut World, action: &[f64]) -> Result<(), SimError> {
        let (lo, hi) = self.action_bounds();
        let a = clip_action(action, &lo, &hi)?;
        let start = self.target;
        for i in 0..3 {
            self.target[i] = (start[i] + a[i] * MAX_STEP).clamp(self.low[i], self.high[i]);
        }
        self.grasp_on = a[3] > 0.0;
        if !self.grasp_on && self.grasped.is_some() {
            self.set_weld(world, None);
        }
        let substeps = (CONTROL_PERIOD / world.timestep()).round().max(1.0) as usize;
        for s in 1..=substeps {
            let f = s as f64 / substeps as f64;
            for i in 0..3 {
                world.data_mut().ctrl_mut()[self.actuators[i]] = start[i] + f * (self.target[i] - start[i]);
            }
            if self.grasp_on {
                self.try_grasp(world);
            }
            world.step(1)?;
        }
        Ok(())
    }

    fn proprio(&self, world: &World) -> Vec<f64> {
        let p = self.position(world);
        let v = world.data().qvel();
        let mut out = p.to_vec();
        out.extend(self.qvel.iter().map(|&i| v[i]));
        out.push(self.grasped.is_some() as u8 as f64);
        out
    }

    fn ee_pose(&self, world: &World) -> Pose {
        Pose { position: Vector3::from(world.body_pos(self.hand)), rotation: UnitQuaternion::identity() }
    }

    fn gripper_opening(&self, _world: &World) -> f64 {
        if self.grasp_on { 0.0 } else { 1.0 }
    }

    fn touched_bodies(&self, world: &World) -> Vec<usize> {
        let mut out: Vec<usize> = world
            .contacts()
            .iter()
            .filter_map(|c| {
                let (g1, g2) = (c.geom[0], c.geom[1]);
                let other = if g1 == self.hand_geom as i32 { g2 } else if g2 == self.hand_geom as i32 { g1 } else { return None };
                (other >= 0).then(|| world.geom_body(other as usize))
            })
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    fn is_grasping(&self, _world: &World, body: usize) -> bool {
        self.grasped == Some(body)
    }

    fn bodies(&self) -> &[usize] {
        &self.bodies
    }

    fn action_for(&self, command: &EeCommand) -> Vec<f64> {
        let mut a: Vec<f64> = command.translation.iter().map(|d| (d / MAX_STEP).clamp(-1.0, 1.0)).collect();
        a.push(if command.close { 1.0 } else { -1.0 });
        a
    }
}
