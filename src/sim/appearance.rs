//! Seeded appearance randomisation for tracker training data: every geom's
//! and material's colour (textures included, which materials tint) scaled
//! per channel, every light's brightness scaled, and every camera moved by
//! a small offset. Only rendering changes; physics and segmentation stay as
//! they are, and the oracle projects through the moved camera.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::World;

/// How far colours and light move: 0 leaves the scene as authored.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Appearance {
    /// Largest change of each colour channel, as a fraction (0.3: x0.7 to x1.3).
    pub colour: f32,
    /// Largest change of each light's brightness, as a fraction.
    pub light: f32,
    /// Largest camera offset along each axis, metres.
    #[serde(default)]
    pub camera: f64,
}

/// The authored colours, kept so that every episode starts from them.
#[derive(Clone, Debug)]
pub struct AuthoredLook {
    geom_rgba: Vec<[f32; 4]>,
    mat_rgba: Vec<[f32; 4]>,
    light_diffuse: Vec<[f32; 3]>,
    cam_pos: Vec<[f64; 3]>,
}

impl AuthoredLook {
    pub fn of(world: &World) -> Self {
        let m = world.model();
        Self { geom_rgba: m.geom_rgba().to_vec(), mat_rgba: m.mat_rgba().to_vec(), light_diffuse: m.light_diffuse().to_vec(), cam_pos: m.cam_pos().to_vec() }
    }

    /// Sets the authored colours changed by one draw from `seed`.
    pub fn apply(&self, world: &mut World, a: &Appearance, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xa99e_a7a4);
        let scale = |r: f32, rng: &mut ChaCha8Rng| if r > 0.0 { 1.0 + rng.random_range(-r..r) } else { 1.0 };
        let geoms: Vec<[f32; 4]> = self.geom_rgba.iter().map(|c| [(c[0] * scale(a.colour, &mut rng)).clamp(0.0, 1.0), (c[1] * scale(a.colour, &mut rng)).clamp(0.0, 1.0), (c[2] * scale(a.colour, &mut rng)).clamp(0.0, 1.0), c[3]]).collect();
        let mats: Vec<[f32; 4]> = self.mat_rgba.iter().map(|c| [(c[0] * scale(a.colour, &mut rng)).clamp(0.0, 1.0), (c[1] * scale(a.colour, &mut rng)).clamp(0.0, 1.0), (c[2] * scale(a.colour, &mut rng)).clamp(0.0, 1.0), c[3]]).collect();
        let lights: Vec<[f32; 3]> = self.light_diffuse.iter().map(|c| {
            let k = scale(a.light, &mut rng);
            [(c[0] * k).max(0.0), (c[1] * k).max(0.0), (c[2] * k).max(0.0)]
        }).collect();
        let cams: Vec<[f64; 3]> = self.cam_pos.iter().map(|p| if a.camera > 0.0 { std::array::from_fn(|k| p[k] + rng.random_range(-a.camera..a.camera)) } else { *p }).collect();
        world.set_look(&geoms, &mats, &lights, &cams);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const XML: &str = r#"<mujoco><asset><material name="m" rgba="0.5 0.5 0.5 1"/></asset>
      <worldbody><light pos="0 0 2" diffuse="0.6 0.6 0.6"/>
      <geom type="plane" size="1 1 0.1" material="m"/>
      <body pos="0 0 0.1"><freejoint/><geom type="box" size="0.05 0.05 0.05" rgba="0.8 0.2 0.2 1"/></body>
      </worldbody></mujoco>"#;

    #[test]
    fn a_draw_changes_colours_and_light_the_same_way_for_a_seed_and_leaves_physics_alone() {
        let mut w = World::from_xml_string(XML, "appearance test").unwrap();
        let look = AuthoredLook::of(&w);
        let before = w.save_state();
        let a = Appearance { colour: 0.3, light: 0.5, camera: 0.0 };
        look.apply(&mut w, &a, 7);
        let (g1, m1, l1) = (w.model().geom_rgba().to_vec(), w.model().mat_rgba().to_vec(), w.model().light_diffuse().to_vec());
        assert_ne!(g1[1], [0.8, 0.2, 0.2, 1.0], "the box's colour changed");
        assert!(g1[1][0] >= 0.8 * 0.7 - 1e-6 && g1[1][0] <= 0.8 * 1.3 + 1e-6);
        assert_ne!(m1[0], [0.5, 0.5, 0.5, 1.0]);
        assert_ne!(l1[0], [0.6, 0.6, 0.6]);
        assert_eq!(g1[1][3], 1.0, "alpha stays");
        look.apply(&mut w, &a, 8);
        assert_ne!(w.model().geom_rgba()[1], g1[1], "another seed, another look");
        look.apply(&mut w, &a, 7);
        assert_eq!(w.model().geom_rgba().to_vec(), g1, "the same seed, the same look (from the authored colours, not compounded)");
        look.apply(&mut w, &Appearance::default(), 7);
        assert_eq!(w.model().geom_rgba()[1], [0.8, 0.2, 0.2, 1.0], "zero strength: as authored");
        assert_eq!(w.save_state(), before, "physics state untouched");
    }
}
