//! Damped least-squares inverse kinematics on a MuJoCo site, using the
//! model's own site Jacobians. It works on the world's data in place and
//! puts the joint positions back afterwards, so the physics state is untouched.

use nalgebra::{Matrix3, Matrix6, Rotation3, SMatrix, UnitQuaternion, Vector3, Vector6};

use super::Pose;
use crate::sim::{SimError, World};

/// The result of one solve.
#[derive(Clone, Debug, PartialEq)]
pub struct IkReport {
    pub q: Vec<f64>,
    /// Remaining position error, metres.
    pub position_error: f64,
    /// Remaining orientation error, radians.
    pub rotation_error: f64,
    pub iterations: usize,
    pub converged: bool,
}

#[derive(Clone, Debug)]
pub struct IkSolver {
    site: usize,
    /// (qpos address, dof address, lower limit, upper limit) per joint.
    joints: Vec<(usize, usize, f64, f64)>,
    pub damping: f64,
    pub max_iterations: usize,
    pub position_tolerance: f64,
    pub rotation_tolerance: f64,
    /// Largest joint change per iteration, radians.
    pub max_step: f64,
}

const N: usize = 6;

impl IkSolver {
    /// An IK solver for `site`, moving the six hinge joints `joints`.
    pub fn new(world: &World, site: &str, joints: &[&str]) -> Result<Self, SimError> {
        let site = world.site_id(site)?;
        let joints = joints
            .iter()
            .map(|name| {
                let j = world.joint_id(name)?;
                let r = world.model().jnt_range()[j];
                Ok((world.joint_qpos_addr(j), world.joint_dof_addr(j), r[0], r[1]))
            })
            .collect::<Result<Vec<_>, SimError>>()?;
        assert_eq!(joints.len(), N, "the IK solver drives six joints");
        Ok(Self {
            site,
            joints,
            damping: 1e-2,
            max_iterations: 200,
            position_tolerance: 1e-4,
            rotation_tolerance: 1e-3,
            max_step: 0.3,
        })
    }

    /// Narrows the range joint `index` may take in solutions (to keep one
    /// branch of the kinematics, such as elbow up).
    pub fn limit_joint(&mut self, index: usize, low: f64, high: f64) {
        let j = &mut self.joints[index];
        j.2 = low.max(j.2);
        j.3 = high.min(j.3);
    }

    pub fn joint_positions(&self, world: &World) -> Vec<f64> {
        let q = world.data().qpos();
        self.joints.iter().map(|j| q[j.0]).collect()
    }

    /// Site pose for joint positions `q` (forward kinematics), leaving the world as it was.
    pub fn forward(&self, world: &mut World, q: &[f64]) -> Pose {
        let saved = self.joint_positions(world);
        self.set(world, q);
        let pose = self.site_pose(world);
        self.set(world, &saved);
        pose
    }

    fn set(&self, world: &mut World, q: &[f64]) {
        let qpos = world.data_mut().qpos_mut();
        for (j, &v) in self.joints.iter().zip(q) {
            qpos[j.0] = v;
        }
        world.kinematics();
    }

    fn site_pose(&self, world: &World) -> Pose {
        let m = Matrix3::from_row_slice(&world.site_mat(self.site));
        Pose {
            position: Vector3::from(world.site_pos(self.site)),
            rotation: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
        }
    }

    /// Joint positions that put the site at `target`, starting from `q0`.
    pub fn solve(&self, world: &mut World, q0: &[f64], target: &Pose) -> IkReport {
        let saved = self.joint_positions(world);
        let mut q: Vec<f64> = q0.iter().zip(&self.joints).map(|(v, j)| v.clamp(j.2, j.3)).collect();
        let mut report = IkReport { q: q.clone(), position_error: f64::INFINITY, rotation_error: f64::INFINITY, iterations: 0, converged: false };
        for it in 0..=self.max_iterations {
            self.set(world, &q);
            let now = self.site_pose(world);
            let ep = target.position - now.position;
            let er = (target.rotation * now.rotation.inverse()).scaled_axis();
            report = IkReport { q: q.clone(), position_error: ep.norm(), rotation_error: er.norm(), iterations: it, converged: false };
            if report.position_error < self.position_tolerance && report.rotation_error < self.rotation_tolerance {
                report.converged = true;
                break;
            }
            if it == self.max_iterations {
                break;
            }
            let (jp, jr) = world.site_jacobian(self.site);
            let nv = jp.len() / 3;
            let mut jac = SMatrix::<f64, 6, N>::zeros();
            for (c, j) in self.joints.iter().enumerate() {
                for r in 0..3 {
                    jac[(r, c)] = jp[r * nv + j.1];
                    jac[(r + 3, c)] = jr[r * nv + j.1];
                }
            }
            let e = Vector6::new(ep.x, ep.y, ep.z, er.x, er.y, er.z);
            let jjt = jac * jac.transpose() + Matrix6::identity() * self.damping.powi(2);
            let Some(inv) = jjt.try_inverse() else { break };
            let mut dq = jac.transpose() * (inv * e);
            let biggest = dq.amax();
            if biggest > self.max_step {
                dq *= self.max_step / biggest;
            }
            for (k, j) in self.joints.iter().enumerate() {
                q[k] = (q[k] + dq[k]).clamp(j.2, j.3);
            }
        }
        self.set(world, &saved);
        report
    }
}
