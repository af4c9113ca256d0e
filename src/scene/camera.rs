//! The pinhole camera: view and projection (OpenGL style, right-handed, looking down −z), the
//! screen mapping, and primary rays for the ground truth.
//!
//! clip = P·V·world with w = −z_view; the far plane is at infinity, so
//! clip z = −z_view − 2·near and NDC z = 1 − 2·near/w runs from −1 at the near plane towards 1.
//! screen_x = (x/w + 1)/2 · W, screen_y = (1 − y/w)/2 · H (y down); pixel (px, py) has its centre
//! at (px + ½, py + ½).

use anyhow::{bail, Result};
use glam::{DMat4, DVec3, DVec4};

/// A validated camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub position: DVec3,
    pub look_at: DVec3,
    pub up: DVec3,
    pub fov_y_deg: f64,
    pub near: f64,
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
            look_at,
            up,
            fov_y_deg,
            near,
        })
    }

    pub fn frame(&self) -> CameraFrame {
        let forward = (self.look_at - self.position).normalize();
        let right = forward.cross(self.up).normalize();
        let up = right.cross(forward);
        CameraFrame { forward, right, up }
    }

    /// World → view (right-handed, camera at the origin looking down −z).
    pub fn view(&self) -> DMat4 {
        let f = self.frame();
        let p = self.position;
        DMat4::from_cols(
            DVec4::new(f.right.x, f.up.x, -f.forward.x, 0.0),
            DVec4::new(f.right.y, f.up.y, -f.forward.y, 0.0),
            DVec4::new(f.right.z, f.up.z, -f.forward.z, 0.0),
            DVec4::new(-f.right.dot(p), -f.up.dot(p), f.forward.dot(p), 1.0),
        )
    }

    /// tan(fov_y / 2).
    pub fn tan_half_fov(&self) -> f64 {
        (self.fov_y_deg.to_radians() * 0.5).tan()
    }

    /// View → clip, OpenGL convention with the far plane at infinity; `aspect` = width/height.
    pub fn projection(&self, aspect: f64) -> DMat4 {
        let f = 1.0 / self.tan_half_fov();
        DMat4::from_cols(
            DVec4::new(f / aspect, 0.0, 0.0, 0.0),
            DVec4::new(0.0, f, 0.0, 0.0),
            DVec4::new(0.0, 0.0, -1.0, -1.0),
            DVec4::new(0.0, 0.0, -2.0 * self.near, 0.0),
        )
    }

    /// World → clip for an image of `width`×`height` pixels.
    pub fn view_projection(&self, width: u32, height: u32) -> DMat4 {
        self.projection(width as f64 / height as f64) * self.view()
    }

    /// The direction of the ray through screen point (sx, sy), scaled so that its view-space
    /// depth is 1: a hit at parameter t lies at w = −z_view = t.
    pub fn ray_direction(
        &self,
        frame: &CameraFrame,
        width: u32,
        height: u32,
        sx: f64,
        sy: f64,
    ) -> DVec3 {
        ray_direction_tan(frame, self.tan_half_fov(), width, height, sx, sy)
    }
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

impl Camera {
    /// d(ray_direction)/d(sx) and d(ray_direction)/d(sy): constant over the screen.
    pub fn ray_direction_derivatives(
        &self,
        frame: &CameraFrame,
        width: u32,
        height: u32,
    ) -> (DVec3, DVec3) {
        let t = self.tan_half_fov();
        let aspect = width as f64 / height as f64;
        (
            frame.right * (2.0 * t * aspect / width as f64),
            frame.up * (-2.0 * t / height as f64),
        )
    }
}

/// Screen position of a clip-space point (w > 0).
pub fn clip_to_screen(clip: DVec4, width: u32, height: u32) -> (f64, f64) {
    (
        (clip.x / clip.w + 1.0) * 0.5 * width as f64,
        (1.0 - clip.y / clip.w) * 0.5 * height as f64,
    )
}
