//! What a rendered camera sees: flat stickers (markers, QR codes, chessboards) posed in the
//! camera's optical frame, and how the image differs from a perfect exposure. Plain data: the
//! simulator computes a scene from its world, `labflow-vision`'s renderer draws it (in the vision
//! worker, which the scene is sent to as JSON).

use crate::error::{ensure_finite, VisionError};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

/// What the camera sees.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    pub items: Vec<SceneItem>,
}

/// One flat sticker in front of the camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneItem {
    /// The item's pose in the camera's optical frame, mm.
    pub camera_from_item: Isometry3<f64>,
    pub kind: ItemKind,
}

/// What is printed on a sticker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ItemKind {
    /// A fiducial marker of side `size_mm` (the outer edge of its black border, the size the
    /// detector is told), on a white margin one code cell wide.
    Marker { dictionary: String, id: u32, size_mm: f64 },
    /// A QR code of side `size_mm` (the outer edge of its finder patterns), on the white quiet
    /// zone of four modules the standard asks for.
    Qr { text: String, size_mm: f64 },
    /// A chessboard with `inner_cols` × `inner_rows` inner corners (the squares are one more in
    /// each direction), the top-left square black, on a white margin one square wide. The item
    /// origin is the centre of the inner-corner grid.
    Chessboard { inner_cols: u32, inner_rows: u32, square_mm: f64 },
}

/// How the image differs from a perfect exposure.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderOptions {
    /// Standard deviation of additive Gaussian sensor noise, grey levels.
    pub noise_sigma: f64,
    /// Standard deviation of a Gaussian optical blur, pixels (0 for none).
    pub blur_sigma: f64,
    /// Multiplies every grey level (exposure).
    pub gain: f64,
    /// Added to every grey level after the gain.
    pub brightness: f64,
    /// Seeds the noise, so a frame can be reproduced exactly.
    pub seed: u64,
    /// Grey level of the plain background.
    pub background: u8,
    /// Subsamples per pixel along each axis when drawing items (antialiasing), 1 to 8.
    pub supersample: u32,
    /// Three-channel BGR output instead of one grey channel.
    pub color: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            noise_sigma: 0.0,
            blur_sigma: 0.0,
            gain: 1.0,
            brightness: 0.0,
            seed: 0,
            background: 128,
            supersample: 3,
            color: false,
        }
    }
}

impl RenderOptions {
    /// Checks the options before rendering with them.
    pub fn validate(&self) -> Result<(), VisionError> {
        ensure_finite("a render option", &[self.noise_sigma, self.blur_sigma, self.gain, self.brightness])?;
        if self.noise_sigma < 0.0 || self.blur_sigma < 0.0 || self.gain < 0.0 {
            return Err(VisionError::InvalidArgument("noise, blur and gain must not be negative".to_string()));
        }
        if !(1..=8).contains(&self.supersample) {
            return Err(VisionError::InvalidArgument(format!("supersampling must be 1 to 8, not {}", self.supersample)));
        }
        Ok(())
    }
}
