//! A headless OpenGL context (EGL pbuffer), one per renderer and thread.

use glutin::api::egl::device::Device;
use glutin::api::egl::display::Display;
use glutin::api::egl::{context::PossiblyCurrentContext, surface::Surface};
use glutin::config::{ConfigSurfaceTypes, ConfigTemplateBuilder};
use glutin::context::{ContextApi, ContextAttributesBuilder, GlProfile, Version};
use glutin::prelude::*;
use glutin::surface::{PbufferSurface, SurfaceAttributesBuilder};
use std::num::NonZeroU32;

use super::SimError;

pub(crate) struct GlContext {
    context: PossiblyCurrentContext,
    surface: Surface<PbufferSurface>,
}

impl GlContext {
    /// Opens a context on the first EGL device that gives one (a GPU's
    /// driver where there is one, else Mesa's software rasteriser).
    pub(crate) fn new() -> Result<Self, SimError> {
        let devices = Device::query_devices().map_err(|e| SimError::Gl(e.to_string()))?;
        let mut last = String::from("no EGL device found");
        for device in devices {
            match Self::open(&device) {
                Ok(ctx) => return Ok(ctx),
                Err(e) => last = e.to_string(),
            }
        }
        Err(SimError::Gl(last))
    }

    fn open(device: &Device) -> glutin::error::Result<Self> {
        // SAFETY: the device comes from EGL's own device query.
        let display = unsafe { Display::with_device(device, None)? };
        let template = ConfigTemplateBuilder::new()
            .with_surface_type(ConfigSurfaceTypes::PBUFFER)
            .with_alpha_size(0)
            .with_depth_size(24)
            .with_stencil_size(8)
            .build();
        // SAFETY: display is initialised; the template asks for ordinary formats.
        let config = unsafe { display.find_configs(template)? }
            .next()
            .ok_or(glutin::error::ErrorKind::NotSupported("no pbuffer config"))?;
        let attrs = ContextAttributesBuilder::new()
            .with_profile(GlProfile::Compatibility)
            .with_context_api(ContextApi::OpenGl(Some(Version::new(2, 0))))
            .build(None);
        // SAFETY: display and config belong together.
        let context = unsafe { display.create_context(&config, &attrs)? };
        let one = NonZeroU32::new(1).unwrap();
        let surface_attrs = SurfaceAttributesBuilder::<PbufferSurface>::new().build(one, one);
        // SAFETY: as above; MuJoCo renders into its own framebuffer object,
        // so the pbuffer only has to exist.
        let surface = unsafe { display.create_pbuffer_surface(&config, &surface_attrs)? };
        let context = context.make_current(&surface)?;
        Ok(Self { context, surface })
    }

    pub(crate) fn make_current(&self) -> Result<(), SimError> {
        self.context.make_current(&self.surface).map_err(|e| SimError::Gl(e.to_string()))
    }
}
