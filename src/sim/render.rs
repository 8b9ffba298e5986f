//! Offscreen rendering of RGB, metric depth and segmentation with MuJoCo's
//! own renderer on a headless EGL context. Images are row-major with the
//! origin at the top-left pixel (OpenGL's bottom-up rows are flipped here).

use mujoco_rs::mujoco_c::*;
use mujoco_rs::prelude::MjrContext;
use std::mem::MaybeUninit;
use std::time::Instant;

use super::gl::GlContext;
use super::{SimError, World};

/// One rendered view: RGB (H x W x 3) and, when asked, depth in metres
/// along the camera axis (H x W).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub depth: Option<Vec<f32>>,
}

impl Frame {
    pub fn depth_at(&self, x: usize, y: usize) -> Option<f32> {
        self.depth.as_ref().map(|d| d[y * self.width + x])
    }
}

/// Which model object each pixel shows: geom id and body id (-1: none),
/// and flex id for pixels on a deformable (-1 elsewhere).
#[derive(Clone, Debug, PartialEq)]
pub struct Segmentation {
    pub width: usize,
    pub height: usize,
    pub geom: Vec<i32>,
    pub body: Vec<i32>,
    pub flex: Vec<i32>,
}

impl Segmentation {
    pub fn body_at(&self, x: usize, y: usize) -> i32 {
        self.body[y * self.width + x]
    }
    /// Pixels showing any of `bodies`, as a mask.
    pub fn mask_of(&self, bodies: &[usize]) -> Vec<bool> {
        self.body.iter().map(|&b| b >= 0 && bodies.contains(&(b as usize))).collect()
    }
}

/// How finely frames are drawn. `None` keeps the model's own setting
/// (`<visual><quality shadowsize offsamples>`), so the default draws the
/// pictures the model's author chose. On a software rasteriser the shadow
/// map and the reflections cost most of a frame's time at small sizes
/// (docs/results/rendering.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderQuality {
    /// Shadow map size in texels (Meta-World's scenes: 4096; genflow's: 1024).
    #[serde(default)]
    pub shadow_size: Option<u32>,
    /// Multisamples of the offscreen buffer (MuJoCo's default: 4; 0: none).
    #[serde(default)]
    pub samples: Option<u32>,
    /// Draw reflective materials' reflections (`false`: matte, faster).
    #[serde(default = "yes")]
    pub reflections: bool,
}

fn yes() -> bool {
    true
}

impl Default for RenderQuality {
    fn default() -> Self {
        Self::AUTHORED
    }
}

impl RenderQuality {
    /// The model's own settings, reflections on.
    pub const AUTHORED: Self = Self { shadow_size: None, samples: None, reflections: true };

    /// Checks the values (the shadow map must be a positive size, at most 8192).
    pub fn validate(&self, key: &str) -> Result<(), String> {
        if let Some(s) = self.shadow_size.filter(|&s| !(16..=8192).contains(&s)) {
            return Err(format!("{key}.shadow_size: expected 16..=8192 texels, got {s}"));
        }
        if let Some(s) = self.samples.filter(|&s| s > 16) {
            return Err(format!("{key}.samples: expected 0..=16, got {s}"));
        }
        Ok(())
    }
}

/// Where one RGB frame's time went, in seconds: each stage is closed by a
/// GL finish, so the rasteriser's deferred work is counted in the stage that
/// queued it (a normal frame overlaps nothing, so the sum is its cost).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FrameProfile {
    /// `mjv_updateScene`: the geoms, lights and camera from the state.
    pub scene_update: f64,
    /// `mjr_render`: the shadow map, the reflections and the main pass.
    pub draw: f64,
    /// `mjr_readPixels`: the multisample resolve and the copy to memory.
    pub read_back: f64,
    /// Turning OpenGL's bottom-up rows into the top-down image.
    pub convert: f64,
}

impl std::ops::AddAssign for FrameProfile {
    fn add_assign(&mut self, o: Self) {
        self.scene_update += o.scene_update;
        self.draw += o.draw;
        self.read_back += o.read_back;
        self.convert += o.convert;
    }
}

impl FrameProfile {
    pub fn total(&self) -> f64 {
        self.scene_update + self.draw + self.read_back + self.convert
    }
}

/// An offscreen renderer for one model at one resolution. Not `Send`:
/// make one per thread.
pub struct Renderer {
    width: usize,
    height: usize,
    scene: Box<mjvScene>,
    option: Box<mjvOption>,
    perturb: Box<mjvPerturb>,
    context: MjrContext,
    gl: GlContext,
    near: f32,
    far: f32,
    reflections: bool,
}

impl Renderer {
    pub fn new(world: &World, width: usize, height: usize) -> Result<Self, SimError> {
        Self::with_quality(world, width, height, RenderQuality::AUTHORED)
    }

    /// A renderer that draws at `quality` (see [`RenderQuality`]).
    pub fn with_quality(world: &World, width: usize, height: usize, quality: RenderQuality) -> Result<Self, SimError> {
        let m = world.model().ffi();
        let (max_w, max_h) = (m.vis.global.offwidth as usize, m.vis.global.offheight as usize);
        if width > max_w || height > max_h || width == 0 || height == 0 {
            return Err(SimError::TooLarge { width, height, max_w, max_h });
        }
        let gl = GlContext::new()?;
        // The shadow map and the multisample buffers are made with the
        // context, from the model's visual settings: a copy of the model
        // carries the requested ones, and the world's own stays as it is.
        let mut context = if quality.shadow_size.is_some() || quality.samples.is_some() {
            let mut copy = world.model().clone();
            // SAFETY: plain numbers of a model this function owns.
            unsafe {
                let q = &mut copy.ffi_mut().vis.quality;
                if let Some(s) = quality.shadow_size {
                    q.shadowsize = s as i32;
                }
                if let Some(s) = quality.samples {
                    q.offsamples = s as i32;
                }
            }
            // SAFETY: `gl` made its context current on this thread.
            unsafe { MjrContext::new(&copy) }
        } else {
            // SAFETY: `gl` made its context current on this thread.
            unsafe { MjrContext::new(world.model()) }
        };
        context.offscreen();
        // SAFETY: the structs are plain C data that MuJoCo's default
        // functions initialise completely before anything reads them.
        let (scene, option, perturb) = unsafe {
            let mut scene = Box::new(MaybeUninit::<mjvScene>::zeroed().assume_init());
            mjv_defaultScene(&mut *scene);
            mjv_makeScene(m, &mut *scene, (m.ngeom + m.nflex * 8 + 500) as i32);
            let mut option = Box::new(MaybeUninit::<mjvOption>::zeroed().assume_init());
            mjv_defaultOption(&mut *option);
            let mut perturb = Box::new(MaybeUninit::<mjvPerturb>::zeroed().assume_init());
            mjv_defaultPerturb(&mut *perturb);
            (scene, option, perturb)
        };
        let extent = m.stat.extent as f32;
        let near = m.vis.map.znear * extent;
        let far = m.vis.map.zfar * extent;
        Ok(Self { width, height, scene, option, perturb, context, gl, near, far, reflections: quality.reflections })
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Turns shadows on or off (they halve software-rendering speed).
    pub fn set_shadows(&mut self, on: bool) {
        self.scene.flags[mjtRndFlag::mjRND_SHADOW as usize] = on as u8;
    }

    /// Turns reflective materials' reflections on or off.
    pub fn set_reflections(&mut self, on: bool) {
        self.reflections = on;
    }

    /// Shows or hides geom group `group` (0..5) in every later render.
    pub fn set_geom_group(&mut self, group: usize, visible: bool) {
        self.option.geomgroup[group] = visible as u8;
    }

    fn update(&mut self, world: &mut World, camera: usize) -> Result<(), SimError> {
        self.gl.make_current()?;
        let mut cam = unsafe { MaybeUninit::<mjvCamera>::zeroed().assume_init() };
        // SAFETY: all pointers are to live, initialised MuJoCo structs of this model.
        unsafe {
            mjv_defaultCamera(&mut cam);
            cam.type_ = mjtCamera::mjCAMERA_FIXED as i32;
            cam.fixedcamid = camera as i32;
            let m = world.model().ffi() as *const mjModel;
            let d = world.data_mut().ffi_mut() as *mut mjData;
            mjv_updateScene(m, d, &*self.option, &*self.perturb, &mut cam,
                mjtCatBit::mjCAT_ALL as i32, &mut *self.scene);
        }
        self.scene.flags[mjtRndFlag::mjRND_REFLECTION as usize] = self.reflections as u8;
        Ok(())
    }

    fn viewport(&self) -> mjrRect {
        mjrRect { left: 0, bottom: 0, width: self.width as i32, height: self.height as i32 }
    }

    /// Draws and reads the pixels back; `between` runs after the draw is
    /// queued (the profile closes its stage there).
    fn draw(&mut self, segment: bool, rgb: &mut [u8], depth: Option<&mut [f32]>, between: impl FnOnce()) {
        self.scene.flags[mjtRndFlag::mjRND_SEGMENT as usize] = segment as u8;
        self.scene.flags[mjtRndFlag::mjRND_IDCOLOR as usize] = segment as u8;
        let vp = self.viewport();
        let con = self.context.ffi() as *const mjrContext;
        // SAFETY: buffers hold width*height pixels; the context is current.
        unsafe { mjr_render(vp, &mut *self.scene, con) };
        between();
        // SAFETY: as above.
        unsafe { mjr_readPixels(rgb.as_mut_ptr(), depth.map_or(std::ptr::null_mut(), |d| d.as_mut_ptr()), vp, con) };
        self.scene.flags[mjtRndFlag::mjRND_SEGMENT as usize] = 0;
        self.scene.flags[mjtRndFlag::mjRND_IDCOLOR as usize] = 0;
    }

    /// Renders the world's current state from a model camera.
    pub fn render(&mut self, world: &mut World, camera: usize, with_depth: bool) -> Result<Frame, SimError> {
        self.update(world, camera)?;
        let (w, h) = (self.width, self.height);
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth = with_depth.then(|| vec![0f32; w * h]);
        self.draw(false, &mut rgb, depth.as_deref_mut(), || {});
        flip_rows(&mut rgb, w * 3);
        if let Some(d) = depth.as_mut() {
            flip_rows(d, w);
            let (near, far) = (self.near, self.far);
            for z in d.iter_mut() {
                // OpenGL's non-linear z-buffer value to distance along the view axis.
                *z = near / (1.0 - *z * (1.0 - near / far));
            }
        }
        Ok(Frame { width: w, height: h, rgb, depth })
    }

    /// Renders one RGB frame as [`Renderer::render`] does, timing its
    /// stages (for `genflow bench sim`; the finishes make it a little slower
    /// than a plain frame).
    pub fn profile(&mut self, world: &mut World, camera: usize) -> Result<(Frame, FrameProfile), SimError> {
        // Seconds since the last mark, after the GL work queued so far is done.
        let lap = |t: &mut Instant| {
            // SAFETY: the renderer's context is current (made so by `update`).
            unsafe { mjr_finish() };
            let s = t.elapsed().as_secs_f64();
            *t = Instant::now();
            s
        };
        let mut t = Instant::now();
        self.update(world, camera)?;
        let scene_update = lap(&mut t);
        let (w, h) = (self.width, self.height);
        let mut rgb = vec![0u8; w * h * 3];
        let mut draw = 0.0;
        self.draw(false, &mut rgb, None, || draw = lap(&mut t));
        let read_back = lap(&mut t);
        flip_rows(&mut rgb, w * 3);
        let convert = t.elapsed().as_secs_f64();
        Ok((Frame { width: w, height: h, rgb, depth: None }, FrameProfile { scene_update, draw, read_back, convert }))
    }

    /// Renders which geom, body and flex each pixel shows.
    pub fn segment(&mut self, world: &mut World, camera: usize) -> Result<Segmentation, SimError> {
        self.update(world, camera)?;
        let (w, h) = (self.width, self.height);
        let mut ids = vec![0u8; w * h * 3];
        self.draw(true, &mut ids, None, || {});
        flip_rows(&mut ids, w * 3);
        // Scene geom index (segid) -> (object type, object id).
        let ngeom = self.scene.ngeom as usize;
        // SAFETY: the scene holds `ngeom` initialised geoms.
        let geoms = unsafe { std::slice::from_raw_parts(self.scene.geoms, ngeom) };
        let mut by_segid = vec![(-1i32, -1i32); ngeom + 1];
        for g in geoms {
            if g.segid >= 0 && (g.segid as usize) < by_segid.len() {
                by_segid[g.segid as usize] = (g.objtype, g.objid);
            }
        }
        let model = world.model();
        let geom_body = model.geom_bodyid();
        let (mut geom, mut body, mut flex) = (vec![-1; w * h], vec![-1; w * h], vec![-1; w * h]);
        for (i, px) in ids.chunks_exact(3).enumerate() {
            let code = px[0] as usize | (px[1] as usize) << 8 | (px[2] as usize) << 16;
            if code == 0 || code > by_segid.len() {
                continue;
            }
            let (objtype, objid) = by_segid[code - 1];
            if objtype == mjtObj::mjOBJ_GEOM as i32 && objid >= 0 {
                geom[i] = objid;
                body[i] = geom_body[objid as usize];
            } else if objtype == mjtObj::mjOBJ_FLEX as i32 && objid >= 0 {
                flex[i] = objid;
            }
        }
        Ok(Segmentation { width: w, height: h, geom, body, flex })
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        let _ = self.gl.make_current();
        // SAFETY: the scene was made by mjv_makeScene and is freed once.
        unsafe { mjv_freeScene(&mut *self.scene) };
    }
}

fn flip_rows<T>(buf: &mut [T], row_len: usize) {
    let rows = buf.len() / row_len;
    for r in 0..rows / 2 {
        let (top, bottom) = buf.split_at_mut((rows - 1 - r) * row_len);
        top[r * row_len..(r + 1) * row_len].swap_with_slice(&mut bottom[..row_len]);
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn flip_rows_reverses_row_order() {
        let mut v = vec![1, 2, 3, 4, 5, 6];
        super::flip_rows(&mut v, 2);
        assert_eq!(v, vec![5, 6, 3, 4, 1, 2]);
    }
}
