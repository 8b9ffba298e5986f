//! A loaded MuJoCo model with its data: stepping, names, state snapshots.

use mujoco_rs::mujoco_c::{mjtState, mjContact};
use mujoco_rs::prelude::*;
use std::path::{Path, PathBuf};

use super::SimError;

/// The integration state: everything `mj_step` reads (time, qpos, qvel,
/// actuator activations, warm start, controls, applied forces, equality
/// activations, mocap poses), so that restoring it replays bit for bit.
const STATE_SPEC: u32 = mjtState::mjSTATE_INTEGRATION as u32;

/// A full simulation state, as saved by [`World::save_state`].
#[derive(Clone, Debug, PartialEq)]
pub struct State(pub Vec<f64>);

/// Where one joint's coordinates start: in qpos and in qvel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct JointAddr {
    pub qpos: usize,
    pub dof: usize,
}

/// The data owns its model, so that per-episode model parameters (such as a
/// weld's relative pose) can be set without rebuilding anything.
pub type Data = MjData<Box<MjModel>>;

pub struct World {
    data: Data,
    source: PathBuf,
}

impl World {
    /// Loads an MJCF file (with its `<include>`s, relative to the file).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, SimError> {
        let path = path.as_ref();
        if !path.is_file() {
            return Err(SimError::MissingFile(path.to_path_buf()));
        }
        let model = MjModel::from_xml(path).map_err(|e| SimError::Load {
            path: path.to_path_buf(),
            message: strip_prefix(&e.to_string()),
        })?;
        Ok(Self::from_model(model, path.to_path_buf()))
    }

    /// Loads MJCF text; `label` names it in errors.
    pub fn from_xml_string(xml: &str, label: &str) -> Result<Self, SimError> {
        let model = MjModel::from_xml_string(xml).map_err(|e| SimError::Load {
            path: PathBuf::from(label),
            message: strip_prefix(&e.to_string()),
        })?;
        Ok(Self::from_model(model, PathBuf::from(label)))
    }

    fn from_model(model: MjModel, source: PathBuf) -> Self {
        let mut data = MjData::new(Box::new(model));
        data.forward();
        Self { data, source }
    }

    pub fn source(&self) -> &Path {
        &self.source
    }
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }
    pub fn data(&self) -> &Data {
        &self.data
    }
    pub fn data_mut(&mut self) -> &mut Data {
        &mut self.data
    }
    /// Numeric data of equality constraint `eq` (mjNEQDATA numbers), for
    /// changes that MuJoCo allows between steps (a weld's relative pose).
    pub fn equality_data_mut(&mut self, eq: usize) -> &mut [f64] {
        // SAFETY: only values change, never sizes or addresses.
        unsafe { &mut self.data.model_mut().eq_data_mut()[eq][..] }
    }
    /// Sets every geom's and material's colour, every light's diffuse
    /// colour and every camera's position (rendering only; see
    /// `appearance.rs`; call `forward` before rendering).
    pub fn set_look(&mut self, geoms: &[[f32; 4]], materials: &[[f32; 4]], lights: &[[f32; 3]], cameras: &[[f64; 3]]) {
        // SAFETY: only values change, never sizes or addresses; the slices
        // come from this model's own arrays.
        let m = unsafe { self.data.model_mut() };
        m.geom_rgba_mut().copy_from_slice(geoms);
        m.mat_rgba_mut().copy_from_slice(materials);
        m.light_diffuse_mut().copy_from_slice(lights);
        m.cam_pos_mut().copy_from_slice(cameras);
    }
    pub fn timestep(&self) -> f64 {
        self.model().ffi().opt.timestep
    }
    pub fn time(&self) -> f64 {
        self.data.ffi().time
    }

    /// Advances `n` physics steps; fails when the state blows up.
    pub fn step(&mut self, n: usize) -> Result<(), SimError> {
        for _ in 0..n {
            self.data.step();
        }
        let warned = self.data.ffi().warning[mujoco_rs::mujoco_c::mjtWarning::mjWARN_BADQACC as usize].number;
        if warned > 0 || self.data.qpos().iter().any(|q| !q.is_finite()) {
            return Err(SimError::Unstable { time: self.time() });
        }
        Ok(())
    }

    /// Recomputes positions and everything derived from them, without stepping.
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// Positions and Jacobian prerequisites only (mj_kinematics + mj_comPos):
    /// cheap enough to call inside an inverse-kinematics loop.
    pub fn kinematics(&mut self) {
        // SAFETY: model and data belong together; both functions only write derived arrays.
        unsafe {
            let m = self.data.model().ffi() as *const _;
            let d = self.data.ffi_mut() as *mut _;
            mujoco_rs::mujoco_c::mj_kinematics(m, d);
            mujoco_rs::mujoco_c::mj_comPos(m, d);
        }
    }

    /// Translational and rotational Jacobians (3 x nv each, row-major) of a site.
    pub fn site_jacobian(&self, site: usize) -> (Vec<f64>, Vec<f64>) {
        self.data.jac_site(true, true, site)
    }

    /// Resets to the model's default pose (qpos0), zero velocity and time.
    pub fn reset(&mut self) {
        self.data.reset();
        self.data.forward();
    }

    pub fn save_state(&self) -> State {
        State(self.data.state(STATE_SPEC).into_vec())
    }

    pub fn restore_state(&mut self, state: &State) -> Result<(), SimError> {
        let expected = self.model().state_size(STATE_SPEC);
        if state.0.len() != expected {
            return Err(SimError::StateSize { got: state.0.len(), expected });
        }
        self.data
            .set_state(&state.0, STATE_SPEC)
            .map_err(|e| SimError::BadState(e.to_string()))?;
        self.data.forward();
        Ok(())
    }

    fn id(&self, obj: MjtObjBase, kind: &'static str, name: &str) -> Result<usize, SimError> {
        self.model()
            .name_to_id(obj, name)
            .ok_or_else(|| SimError::UnknownName { kind, name: name.to_string() })
    }
    pub fn body_id(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_BODY, "body", name)
    }
    pub fn geom_id(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_GEOM, "geom", name)
    }
    pub fn site_id(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_SITE, "site", name)
    }
    pub fn joint_id(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_JOINT, "joint", name)
    }
    pub fn actuator_id(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_ACTUATOR, "actuator", name)
    }
    pub fn camera_id(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_CAMERA, "camera", name)
    }
    pub fn equality_id(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_EQUALITY, "equality", name)
    }

    /// Name of an object, or "" when it has none.
    pub fn name_of(&self, obj: MjtObjBase, id: usize) -> String {
        self.model().id_to_name(obj, id).unwrap_or_default().to_string()
    }

    /// Address of a joint's first position coordinate in qpos.
    pub fn joint_qpos_addr(&self, joint: usize) -> usize {
        self.model().jnt_qposadr()[joint] as usize
    }
    /// Puts the body of the free joint whose qpos starts at `qpos` at `pos`,
    /// unrotated (identity quaternion). Velocities are left as they are.
    pub fn place_free(&mut self, qpos: usize, pos: [f64; 3]) {
        let q = self.data_mut().qpos_mut();
        q[qpos..qpos + 3].copy_from_slice(&pos);
        q[qpos + 3..qpos + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    }

    /// Address of a joint's first velocity coordinate in qvel.
    pub fn joint_dof_addr(&self, joint: usize) -> usize {
        self.model().jnt_dofadr()[joint] as usize
    }

    /// Both addresses of a joint, for a task that sets its position and
    /// clears its velocity at a reset.
    pub fn joint_addr(&self, joint: usize) -> JointAddr {
        JointAddr { qpos: self.joint_qpos_addr(joint), dof: self.joint_dof_addr(joint) }
    }

    pub fn body_pos(&self, body: usize) -> [f64; 3] {
        self.data.xpos()[body]
    }
    /// Body orientation as a quaternion (w, x, y, z).
    pub fn body_quat(&self, body: usize) -> [f64; 4] {
        self.data.xquat()[body]
    }
    /// Body orientation as a unit quaternion.
    pub fn body_rotation(&self, body: usize) -> nalgebra::UnitQuaternion<f64> {
        let q = self.body_quat(body);
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
    }
    /// Body rotation matrix, row-major.
    pub fn body_mat(&self, body: usize) -> [f64; 9] {
        self.data.xmat()[body]
    }
    pub fn site_pos(&self, site: usize) -> [f64; 3] {
        self.data.site_xpos()[site]
    }
    pub fn site_mat(&self, site: usize) -> [f64; 9] {
        self.data.site_xmat()[site]
    }
    pub fn geom_body(&self, geom: usize) -> usize {
        self.model().geom_bodyid()[geom] as usize
    }
    /// The root body of the kinematic subtree a body belongs to.
    pub fn root_body(&self, body: usize) -> usize {
        self.model().body_rootid()[body] as usize
    }

    /// The active contacts of this step.
    pub fn contacts(&self) -> &[mjContact] {
        let d = self.data.ffi();
        if d.ncon <= 0 {
            return &[];
        }
        // SAFETY: MuJoCo keeps `ncon` valid contacts at `contact`.
        unsafe { std::slice::from_raw_parts(d.contact, d.ncon as usize) }
    }

    /// Pairs of bodies in contact (geom contacts only; flex contacts report -1).
    pub fn contact_bodies(&self) -> impl Iterator<Item = (i64, i64)> + '_ {
        self.contacts().iter().map(|c| {
            let b = |g: i32| if g >= 0 { self.geom_body(g as usize) as i64 } else { -1 };
            (b(c.geom[0]), b(c.geom[1]))
        })
    }

    /// The bodies outside `own` (a robot's bodies) that touch one of `own`'s,
    /// sorted, each once.
    pub fn bodies_touching(&self, own: &[usize]) -> Vec<usize> {
        let inside = |x: i64| x >= 0 && own.contains(&(x as usize));
        let mut out: Vec<usize> = self
            .contact_bodies()
            .filter_map(|(a, b)| match (inside(a), inside(b)) {
                (true, false) if b >= 0 => Some(b as usize),
                (false, true) if a >= 0 => Some(a as usize),
                _ => None,
            })
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }
}

fn strip_prefix(message: &str) -> String {
    message.trim_start_matches("model load failed: ").trim().to_string()
}
