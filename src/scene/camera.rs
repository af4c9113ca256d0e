//! The pinhole camera: view and projection (OpenGL style, right-handed, looking down −z), the
//! screen mapping, and primary rays for the ground truth.
//!
//! clip = P·V·world with w = −z_view; the far plane is at infinity, so
//! clip z = −z_view − 2·near and NDC z = 1 − 2·near/w runs from −1 at the near plane towards 1.
//! screen_x = (x/w + 1)/2 · W, screen_y = (1 − y/w)/2 · H (y down); pixel (px, py) has its centre
//! at (px + ½, py + ½).

use anyhow::{bail, Result};
use glam::{DMat4, DVec3, DVec4};

/// A validated camera: a look-at camera with a vertical field of view (its projection follows
/// the image's aspect), or a view and a projection matrix given as they are.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// The eye point in world space.
    pub position: DVec3,
    /// Near clip plane distance (view-space depth).
    pub near: f64,
    pub lens: Lens,
}

/// How a camera was given.
#[derive(Clone, Debug, PartialEq)]
pub enum Lens {
    /// `position`, `look_at`, `up`, `fov_y_deg`: the projection's aspect is the image's.
    LookAt {
        look_at: DVec3,
        up: DVec3,
        fov_y_deg: f64,
    },
    /// A world → view matrix (affine, invertible) and a view → clip matrix (a pinhole
    /// projection with w = −z_view), used as given at every image size.
    Matrices { view: DMat4, projection: DMat4 },
}

/// Primary rays through screen points: direction(sx, sy) is scaled so that its view-space depth
/// is 1 (a hit at parameter t lies at w = −z_view = t).
#[derive(Clone, Copy, Debug)]
pub enum Rays {
    /// The look-at camera's frame and tan(fov_y / 2).
    LookAt {
        frame: CameraFrame,
        tan_half_fov: f64,
        width: u32,
        height: u32,
    },
    /// Direction = `origin` + sx·`dx` + sy·`dy` (affine in the screen point).
    Matrices { origin: DVec3, dx: DVec3, dy: DVec3 },
}

impl Rays {
    pub fn direction(&self, sx: f64, sy: f64) -> DVec3 {
        match self {
            Rays::LookAt {
                frame,
                tan_half_fov,
                width,
                height,
            } => ray_direction_tan(frame, *tan_half_fov, *width, *height, sx, sy),
            Rays::Matrices { origin, dx, dy } => *origin + *dx * sx + *dy * sy,
        }
    }
}

/// The camera's orthonormal frame in world space.
#[derive(Clone, Copy, Debug)]
pub struct CameraFrame {
    /// Unit view direction (view-space −z).
    pub forward: DVec3,
    /// Unit view-space +x.
    pub right: DVec3,
    /// Unit view-space +y.
    pub up: DVec3,
}

impl Camera {
    /// Check the camera and make it. Errors name the offending `camera.*` key.
    pub fn new(
        position: DVec3,
        look_at: DVec3,
        up: DVec3,
        fov_y_deg: f64,
        near: f64,
    ) -> Result<Camera> {
        for (key, v) in [("position", position), ("look_at", look_at), ("up", up)] {
            if !v.is_finite() {
                bail!("camera.{key} = {v} is not finite");
            }
        }
        if !(fov_y_deg.is_finite() && fov_y_deg > 0.0 && fov_y_deg < 180.0) {
            bail!("camera.fov_y_deg = {fov_y_deg} is invalid (expected 0 < fov_y_deg < 180)");
        }
        if !(near.is_finite() && near > 0.0) {
            bail!("camera.near = {near} is invalid (expected a finite value > 0)");
        }
        let dir = look_at - position;
        let scale = position.abs().max(look_at.abs()).max_element().max(1.0);
        if dir.length() <= 1e-12 * scale {
            bail!(
                "camera.look_at {look_at} equals camera.position: the view direction is undefined"
            );
        }
        if up.length() == 0.0 {
            bail!("camera.up is the zero vector");
        }
        let sin = dir.normalize().cross(up.normalize()).length();
        if sin < 1e-9 {
            bail!("camera.up {up} is parallel to the view direction (camera.look_at − camera.position)");
        }
        Ok(Camera {
            position,
            near,
            lens: Lens::LookAt {
                look_at,
                up,
                fov_y_deg,
            },
        })
    }

    /// A camera from a world → view matrix and a view → clip matrix (both as `glam` matrices,
    /// i.e. acting on column vectors: clip = P·V·(x, y, z, 1)). Checked: finite; V affine (last
    /// row 0 0 0 1) and invertible; P a pinhole projection with w = −z_view: last row
    /// (0, 0, −1, 0), no translation in its x and y rows, an invertible 2×2 upper-left block, a
    /// z row (0, 0, a, b) whose near plane n = b/(a − 1) is finite and > 0 (a = −1, b = −2n is
    /// the far plane at infinity; a finite far plane is accepted, its depth is only stored).
    /// Errors name `what` (`camera.view`, `camera.projection`).
    pub fn from_matrices(view: DMat4, projection: DMat4) -> Result<Camera> {
        let rows = |m: &DMat4| -> [[f64; 4]; 4] { m.transpose().to_cols_array_2d() };
        let (v, p) = (rows(&view), rows(&projection));
        if !view.is_finite() {
            bail!("camera.view has a value that is not finite");
        }
        if !projection.is_finite() {
            bail!("camera.projection has a value that is not finite");
        }
        if v[3] != [0.0, 0.0, 0.0, 1.0] {
            bail!(
                "camera.view's last row is {:?}: a view matrix is affine (expected [0, 0, 0, 1])",
                v[3]
            );
        }
        let det = view.determinant();
        let scale = (0..3)
            .map(|i| v[i][..3].iter().map(|x| x * x).sum::<f64>().sqrt())
            .product::<f64>();
        if !(det.abs() > 1e-12 * scale) {
            bail!("camera.view is not invertible (determinant {det})");
        }
        if p[3] != [0.0, 0.0, -1.0, 0.0] {
            bail!(
                "camera.projection's last row is {:?}: texsim takes a perspective projection with w = −z_view, so that w > 0 in front of the camera (expected [0, 0, -1, 0])",
                p[3]
            );
        }
        if p[0][3] != 0.0 || p[1][3] != 0.0 {
            bail!("camera.projection's x and y rows end in {} and {}: a pinhole projection has no translation there (expected 0)", p[0][3], p[1][3]);
        }
        let m_det = p[0][0] * p[1][1] - p[0][1] * p[1][0];
        if !(m_det.abs()
            > 1e-12 * (p[0][0].abs() + p[0][1].abs()) * (p[1][0].abs() + p[1][1].abs()))
        {
            bail!("camera.projection maps the view plane to a line: its upper-left 2×2 block is not invertible");
        }
        if p[2][0] != 0.0 || p[2][1] != 0.0 {
            bail!(
                "camera.projection's z row is {:?}: expected [0, 0, a, b]",
                p[2]
            );
        }
        let near = p[2][3] / (p[2][2] - 1.0);
        if !(near.is_finite() && near > 0.0) {
            bail!("camera.projection's z row [0, 0, {}, {}] puts the near plane at {near} (expected a finite near distance > 0: a = −1, b = −2·near for the far plane at infinity)", p[2][2], p[2][3]);
        }
        let position = view.inverse().transform_point3(DVec3::ZERO);
        if !position.is_finite() {
            bail!("camera.view is not invertible");
        }
        Ok(Camera {
            position,
            near,
            lens: Lens::Matrices { view, projection },
        })
    }

    /// The projection of a GL frustum (`glFrustum` with the far plane at infinity): the near
    /// plane's rectangle [left, right] × [bottom, top] at distance `near`.
    pub fn frustum(left: f64, right: f64, bottom: f64, top: f64, near: f64) -> Result<DMat4> {
        for (k, x) in [
            ("left", left),
            ("right", right),
            ("bottom", bottom),
            ("top", top),
            ("near", near),
        ] {
            if !x.is_finite() {
                bail!("camera.frustum.{k} = {x} is not finite");
            }
        }
        if !(near > 0.0) {
            bail!("camera.frustum.near = {near} is invalid (expected > 0)");
        }
        if !(right > left && top > bottom) {
            bail!("camera.frustum is empty: expected left < right and bottom < top (got [{left}, {right}] × [{bottom}, {top}])");
        }
        Ok(DMat4::from_cols(
            DVec4::new(2.0 * near / (right - left), 0.0, 0.0, 0.0),
            DVec4::new(0.0, 2.0 * near / (top - bottom), 0.0, 0.0),
            DVec4::new(
                (right + left) / (right - left),
                (top + bottom) / (top - bottom),
                -1.0,
                -1.0,
            ),
            DVec4::new(0.0, 0.0, -2.0 * near, 0.0),
        ))
    }

    /// The look-at camera's frame (view-space axes in world space); for matrices, the view
    /// matrix's inverse applied to the view axes, normalised.
    pub fn frame(&self) -> CameraFrame {
        match &self.lens {
            Lens::LookAt { look_at, up, .. } => {
                let forward = (*look_at - self.position).normalize();
                let right = forward.cross(*up).normalize();
                let up = right.cross(forward);
                CameraFrame { forward, right, up }
            }
            Lens::Matrices { view, .. } => {
                let inv = view.inverse();
                CameraFrame {
                    forward: inv.transform_vector3(-DVec3::Z).normalize(),
                    right: inv.transform_vector3(DVec3::X).normalize(),
                    up: inv.transform_vector3(DVec3::Y).normalize(),
                }
            }
        }
    }

    /// World → view (right-handed, camera at the origin looking down −z).
    pub fn view(&self) -> DMat4 {
        match &self.lens {
            Lens::LookAt { .. } => {
                let f = self.frame();
                let p = self.position;
                DMat4::from_cols(
                    DVec4::new(f.right.x, f.up.x, -f.forward.x, 0.0),
                    DVec4::new(f.right.y, f.up.y, -f.forward.y, 0.0),
                    DVec4::new(f.right.z, f.up.z, -f.forward.z, 0.0),
                    DVec4::new(-f.right.dot(p), -f.up.dot(p), f.forward.dot(p), 1.0),
                )
            }
            Lens::Matrices { view, .. } => *view,
        }
    }

    /// View → clip, OpenGL convention with the far plane at infinity; `aspect` = width/height
    /// (a matrix camera's projection is used as given).
    pub fn projection(&self, aspect: f64) -> DMat4 {
        match &self.lens {
            Lens::LookAt { fov_y_deg, .. } => {
                let f = 1.0 / tan_half(*fov_y_deg);
                DMat4::from_cols(
                    DVec4::new(f / aspect, 0.0, 0.0, 0.0),
                    DVec4::new(0.0, f, 0.0, 0.0),
                    DVec4::new(0.0, 0.0, -1.0, -1.0),
                    DVec4::new(0.0, 0.0, -2.0 * self.near, 0.0),
                )
            }
            Lens::Matrices { projection, .. } => *projection,
        }
    }

    /// World → clip for an image of `width`×`height` pixels.
    pub fn view_projection(&self, width: u32, height: u32) -> DMat4 {
        self.projection(width as f64 / height as f64) * self.view()
    }

    /// Primary rays for an image of `width`×`height` pixels.
    pub fn rays(&self, width: u32, height: u32) -> Rays {
        match &self.lens {
            Lens::LookAt { fov_y_deg, .. } => Rays::LookAt {
                frame: self.frame(),
                tan_half_fov: tan_half(*fov_y_deg),
                width,
                height,
            },
            Lens::Matrices { view, projection } => {
                // ndc = M·(x, y) − (P02, P12) at view depth 1 (z = −1, w = 1): solve for (x, y).
                let p = projection.transpose().to_cols_array_2d();
                let det = p[0][0] * p[1][1] - p[0][1] * p[1][0];
                let solve = |nx: f64, ny: f64| {
                    let (a, b) = (nx + p[0][2], ny + p[1][2]);
                    let x = (a * p[1][1] - b * p[0][1]) / det;
                    let y = (p[0][0] * b - p[1][0] * a) / det;
                    (x, y)
                };
                let inv = view.inverse();
                let world = |nx: f64, ny: f64, z: f64| {
                    let (x, y) = solve(nx, ny);
                    inv.transform_vector3(DVec3::new(x, y, z))
                };
                let at = |nx: f64, ny: f64| world(nx, ny, -1.0);
                let origin = at(-1.0, 1.0);
                // ndc_x = 2·sx/W − 1, ndc_y = 1 − 2·sy/H: linear in (sx, sy).
                let dx = at(1.0, 1.0) - origin;
                let dy = at(-1.0, -1.0) - origin;
                Rays::Matrices {
                    origin,
                    dx: dx / width as f64,
                    dy: dy / height as f64,
                }
            }
        }
    }

    /// The direction of the ray through screen point (sx, sy), scaled so that its view-space
    /// depth is 1: a hit at parameter t lies at w = −z_view = t.
    pub fn ray_direction(&self, width: u32, height: u32, sx: f64, sy: f64) -> DVec3 {
        self.rays(width, height).direction(sx, sy)
    }
}

/// tan(fov_y / 2) of a field of view in degrees.
fn tan_half(fov_y_deg: f64) -> f64 {
    (fov_y_deg.to_radians() * 0.5).tan()
}

/// [`Camera::ray_direction`] with its `tan_half_fov` computed once (a ray caster's hot loop).
pub fn ray_direction_tan(
    frame: &CameraFrame,
    t: f64,
    width: u32,
    height: u32,
    sx: f64,
    sy: f64,
) -> DVec3 {
    let (dx, dy) = ray_offsets(t, width, height, sx, sy);
    frame.forward + frame.right * dx + frame.up * dy
}

/// View-space (x, y) at depth 1 of screen point (sx, sy); t = tan(fov_y / 2).
fn ray_offsets(t: f64, width: u32, height: u32, sx: f64, sy: f64) -> (f64, f64) {
    let aspect = width as f64 / height as f64;
    let ndc_x = 2.0 * sx / width as f64 - 1.0;
    let ndc_y = 1.0 - 2.0 * sy / height as f64;
    (ndc_x * t * aspect, ndc_y * t)
}

impl Rays {
    /// d(direction)/d(sx) and d(direction)/d(sy): constant over the screen.
    pub fn derivatives(&self) -> (DVec3, DVec3) {
        match self {
            Rays::LookAt {
                frame,
                tan_half_fov: t,
                width,
                height,
            } => {
                let aspect = *width as f64 / *height as f64;
                (
                    frame.right * (2.0 * t * aspect / *width as f64),
                    frame.up * (-2.0 * t / *height as f64),
                )
            }
            Rays::Matrices { dx, dy, .. } => (*dx, *dy),
        }
    }
}

/// Screen position of a clip-space point (w > 0).
pub fn clip_to_screen(clip: DVec4, width: u32, height: u32) -> (f64, f64) {
    (
        (clip.x / clip.w + 1.0) * 0.5 * width as f64,
        (1.0 - clip.y / clip.w) * 0.5 * height as f64,
    )
}
