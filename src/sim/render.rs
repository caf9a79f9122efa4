//! Headless rendering: an OSMesa (software OpenGL) context, MuJoCo's abstract scene
//! (`mjvScene`) and GPU context (`mjrContext`), read back as top-down RGB rows.
//!
//! OSMesa is bound through the `osmesa-sys` crate, which loads `libOSMesa.so` (Debian's
//! libosmesa6-dev) when the first renderer is made, so marvel starts without it and only
//! rendering needs it. The library is then made global (`RTLD_GLOBAL`) for MuJoCo 2.2's GL
//! loader, which looks up the OSMesa entry points in the process; no EGL/GLX library is loaded
//! (the loader probes EGL before OSMesa, so a process that also had libEGL loaded would pick
//! the wrong platform). Works with no display and no GPU. A `Renderer` is bound to the thread
//! that created it (it is neither `Send` nor `Sync`).

use std::ptr::NonNull;

use osmesa_sys::{OSMesaContext, OsMesa, OSMESA_RGBA};

use super::data::Data;
use super::error::{guarded, init, SimError};
use super::ffi;
use super::model::{Model, ObjKind};

/// Image size and the optional, costly lighting effects.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    pub width: usize,
    pub height: usize,
    /// Shadows (a 4096² shadow map in the gym Hopper scene; about 4x slower with llvmpipe).
    pub shadows: bool,
    /// Floor reflection.
    pub reflection: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width: 640,
            height: 480,
            shadows: false,
            reflection: false,
        }
    }
}

/// Where the camera looks: it either tracks a body (follows its center of mass, like gym's
/// "track" camera) or looks at a fixed point.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSpec {
    /// Body to track; `None` for a fixed look-at point.
    pub track_body: Option<&'static str>,
    pub lookat: [f64; 3],
    pub distance: f64,
    /// Degrees around the vertical axis.
    pub azimuth: f64,
    /// Degrees; negative looks down.
    pub elevation: f64,
}

/// Largest image side OSMesa (llvmpipe) accepts.
const MAX_SIDE: usize = 16384;

/// OpenGL's `GL_UNSIGNED_BYTE`: one byte per colour channel.
const GL_UNSIGNED_BYTE: u32 = 0x1401;

/// The file name `osmesa-sys` opens.
const OSMESA_LIBRARY: &std::ffi::CStr = c"libOSMesa.so";

/// libOSMesa's entry points, loaded once per process, with the library made global for
/// MuJoCo's GL loader.
fn osmesa() -> Result<&'static OsMesa, SimError> {
    let lib = OsMesa::try_loading().map_err(|e| {
        SimError::Render(format!(
            "cannot load libOSMesa.so for off-screen rendering ({e:?}); install libosmesa6-dev"
        ))
    })?;
    // Re-opening the loaded library with RTLD_NOLOAD | RTLD_GLOBAL puts its symbols into the
    // process's global scope (dlopen(3)); the handle is kept for the life of the process, as
    // osmesa-sys keeps its own.
    // SAFETY: a NUL-terminated name; with RTLD_NOLOAD nothing new is loaded or initialised.
    let global = unsafe {
        libc::dlopen(
            OSMESA_LIBRARY.as_ptr(),
            libc::RTLD_NOW | libc::RTLD_GLOBAL | libc::RTLD_NOLOAD,
        )
    };
    if global.is_null() {
        return Err(SimError::Render(
            "libOSMesa.so is loaded but cannot be made global for MuJoCo's GL loader".into(),
        ));
    }
    Ok(lib)
}

/// An off-screen renderer for one model.
pub struct Renderer {
    lib: &'static OsMesa,
    osmesa: OSMesaContext,
    /// OSMesa's default framebuffer; must outlive the context.
    gl_buffer: Vec<u8>,
    /// A private copy of the model whose off-screen buffer size is set to the image size.
    model: NonNull<ffi::mjModel>,
    scene: Box<ffi::mjvScene>,
    context: Box<ffi::mjrContext>,
    option: Box<ffi::mjvOption>,
    camera: ffi::mjvCamera,
    /// The tracked body's id, for [`Renderer::center_on_tracked_body`].
    track_id: Option<usize>,
    viewport: ffi::mjrRect,
    bottom_up: Vec<u8>,
    rgb: Vec<u8>,
}

impl Renderer {
    /// Creates the OSMesa context and MuJoCo's scene and render context for `model`.
    pub fn new(
        model: &Model,
        options: &RenderOptions,
        camera: &CameraSpec,
    ) -> Result<Renderer, SimError> {
        init()?;
        let (w, h) = (options.width, options.height);
        if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
            return Err(SimError::Render(format!(
                "image size {w}x{h} is outside 1..={MAX_SIDE} pixels per side"
            )));
        }
        let track_id = match camera.track_body {
            Some(name) => Some(model.id(ObjKind::Body, name)?),
            None => None,
        };
        let lib = osmesa()?;
        let mut gl_buffer = vec![0u8; w * h * 4];
        // SAFETY: plain constructor; a null result is handled.
        let osmesa =
            unsafe { (lib.OSMesaCreateContextExt)(OSMESA_RGBA, 24, 8, 0, std::ptr::null_mut()) };
        if osmesa.is_null() {
            return Err(SimError::Render(
                "OSMesaCreateContextExt failed (is libosmesa6 installed?)".into(),
            ));
        }
        // SAFETY: the buffer holds w*h RGBA bytes and is kept alive in the Renderer.
        let ok = unsafe {
            (lib.OSMesaMakeCurrent)(
                osmesa,
                gl_buffer.as_mut_ptr().cast(),
                GL_UNSIGNED_BYTE,
                w as i32,
                h as i32,
            )
        };
        if ok == 0 {
            // SAFETY: the context was created above.
            unsafe { (lib.OSMesaDestroyContext)(osmesa) };
            return Err(SimError::Render("OSMesaMakeCurrent failed".into()));
        }
        let model_copy = match model.copy_raw() {
            Ok(m) => m,
            Err(e) => {
                // SAFETY: the context was created above.
                unsafe { (lib.OSMesaDestroyContext)(osmesa) };
                return Err(e);
            }
        };
        // SAFETY: the copy is private to this renderer; zeroed structs are immediately
        // initialised by MuJoCo's default constructors, as in MuJoCo's record.cc sample.
        let mut renderer = unsafe {
            (*model_copy.as_ptr()).vis.global.offwidth = w as i32;
            (*model_copy.as_ptr()).vis.global.offheight = h as i32;
            let mut r = Renderer {
                lib,
                osmesa,
                gl_buffer,
                model: model_copy,
                scene: Box::new(std::mem::zeroed()),
                context: Box::new(std::mem::zeroed()),
                option: Box::new(std::mem::zeroed()),
                camera: std::mem::zeroed(),
                track_id,
                viewport: ffi::mjrRect {
                    left: 0,
                    bottom: 0,
                    width: w as i32,
                    height: h as i32,
                },
                bottom_up: vec![0u8; w * h * 3],
                rgb: vec![0u8; w * h * 3],
            };
            ffi::mjv_defaultScene(&mut *r.scene);
            ffi::mjr_defaultContext(&mut *r.context);
            ffi::mjv_defaultOption(&mut *r.option);
            ffi::mjv_defaultCamera(&mut r.camera);
            r
        };
        let m = renderer.model.as_ptr();
        let (scene, context): (*mut ffi::mjvScene, *mut ffi::mjrContext) =
            (&mut *renderer.scene, &mut *renderer.context);
        // SAFETY: valid model copy and default-initialised scene/context; a GL context is
        // current. Errors (e.g. "OpenGL version 1.5 or higher required") unwind to `guarded`;
        // Drop then frees whatever was made (MuJoCo's free functions accept default structs).
        guarded(|| unsafe {
            ffi::mjv_makeScene(m, scene, 2000);
            ffi::mjr_makeContext(m, context, ffi::mjFONTSCALE_100 as i32);
            ffi::mjr_setBuffer(ffi::mjFB_OFFSCREEN as i32, context);
        })
        .map_err(|e| SimError::Render(e.to_string()))?;
        if renderer.context.currentBuffer != ffi::mjFB_OFFSCREEN as i32 {
            return Err(SimError::Render(
                "the off-screen framebuffer is not supported by this OpenGL".into(),
            ));
        }
        renderer.scene.flags[ffi::mjRND_SHADOW as usize] = u8::from(options.shadows);
        renderer.scene.flags[ffi::mjRND_REFLECTION as usize] = u8::from(options.reflection);
        let cam = &mut renderer.camera;
        match track_id {
            Some(id) => {
                cam.type_ = ffi::mjCAMERA_TRACKING as i32;
                cam.trackbodyid = id as i32;
                // MuJoCo moves a tracking camera's look-at point a fifth of the way to the body
                // per frame; it starts here, and `center_on_tracked_body` puts it on the body.
                cam.lookat = camera.lookat;
            }
            None => {
                cam.type_ = ffi::mjCAMERA_FREE as i32;
                cam.lookat = camera.lookat;
            }
        }
        cam.distance = camera.distance;
        cam.azimuth = camera.azimuth;
        cam.elevation = camera.elevation;
        Ok(renderer)
    }

    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.viewport.width as usize
    }
    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.viewport.height as usize
    }

    fn check_data(&self, data: &Data) -> Result<(), SimError> {
        // SAFETY: the layouts of the private copy and the shared model are identical (same
        // compiled model), so `data` matches it.
        let same = unsafe {
            let (a, b) = (&*self.model.as_ptr(), &*data.model().raw());
            a.nq == b.nq && a.nv == b.nv && a.nbody == b.nbody && a.ngeom == b.ngeom
        };
        if same {
            Ok(())
        } else {
            Err(SimError::Invalid(
                "render: data belongs to another model".into(),
            ))
        }
    }

    /// Puts a tracking camera's look-at point on the tracked body's center of mass in `data`
    /// (its subtree's, as MuJoCo tracks it). MuJoCo itself only moves the point a fifth of the
    /// way per frame, so without this the first frames of an episode look at where the body was
    /// (or at the starting point) and crop it. A fixed camera is left as it is.
    pub fn center_on_tracked_body(&mut self, data: &mut Data) -> Result<(), SimError> {
        self.check_data(data)?;
        if let Some(id) = self.track_id {
            // SAFETY: subtree_com holds 3 * nbody values and id < nbody (a body id of this
            // model, checked at construction); the data matches the model (checked above).
            unsafe {
                let com = (*data.raw()).subtree_com.add(3 * id);
                self.camera.lookat = [*com, *com.add(1), *com.add(2)];
            }
        }
        Ok(())
    }

    /// Renders the current state of `data` and returns the image as RGB rows, top row first.
    /// `data` must belong to the model the renderer was made for.
    pub fn render(&mut self, data: &mut Data) -> Result<&[u8], SimError> {
        self.check_data(data)?;
        let m = self.model.as_ptr();
        let d = data.raw();
        let (opt, cam, scene, context) = (
            &*self.option as *const ffi::mjvOption,
            &mut self.camera as *mut ffi::mjvCamera,
            &mut *self.scene as *mut ffi::mjvScene,
            &*self.context as *const ffi::mjrContext,
        );
        let (lib, viewport, osmesa, buf) = (
            self.lib,
            self.viewport,
            self.osmesa,
            self.gl_buffer.as_ptr(),
        );
        let pixels = self.bottom_up.as_mut_ptr();
        // SAFETY: all pointers are owned by this renderer and valid; the pixel buffer holds
        // width*height*3 bytes, which is what mjr_readPixels writes.
        guarded(|| unsafe {
            (lib.OSMesaMakeCurrent)(
                osmesa,
                buf as *mut std::ffi::c_void,
                GL_UNSIGNED_BYTE,
                viewport.width,
                viewport.height,
            );
            ffi::mjv_updateScene(
                m,
                d,
                opt,
                std::ptr::null(),
                cam,
                ffi::mjCAT_ALL as i32,
                scene,
            );
            ffi::mjr_render(viewport, scene, context);
            ffi::mjr_readPixels(pixels, std::ptr::null_mut(), viewport, context);
        })
        .map_err(|e| SimError::Render(e.to_string()))?;
        // OpenGL's rows come bottom-up; images are stored top-down.
        let row = self.width() * 3;
        for (dst, src) in self
            .rgb
            .chunks_exact_mut(row)
            .zip(self.bottom_up.chunks_exact(row).rev())
        {
            dst.copy_from_slice(src);
        }
        Ok(&self.rgb)
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // SAFETY: everything was created by `new`; MuJoCo's free functions accept
        // default-initialised (never made) structs.
        unsafe {
            (self.lib.OSMesaMakeCurrent)(
                self.osmesa,
                self.gl_buffer.as_mut_ptr().cast(),
                GL_UNSIGNED_BYTE,
                self.viewport.width,
                self.viewport.height,
            );
            ffi::mjr_freeContext(&mut *self.context);
            ffi::mjv_freeScene(&mut *self.scene);
            ffi::mj_deleteModel(self.model.as_ptr());
            (self.lib.OSMesaDestroyContext)(self.osmesa);
        }
    }
}
