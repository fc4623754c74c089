//! The HiBall sensor unit (paper §4.1) and its camera models (§5.1).
//!
//! - [`geometry`]: the design body — a regular dodecahedron, 6 lenses in the upper faces, 6 LEPDs
//!   on the opposite lower faces, the 26 views and their stable numbering, dimensions with their
//!   reasoning, fields of view (all < 6°, §6.1.1) and why the primary views are 63.4° apart
//!   rather than the paper's 57°.
//! - [`optics`]: [`TrueOptics`], the simulator's physical truth for one manufactured unit —
//!   placement errors, lens distortion, LEPD pincushion; [`TrueOptics::image`] says where an LED
//!   lands in a view (or that it is not seen).
//! - [`calibrate`]: the bench calibration's fit (§5.1) from measured rays to a [`CameraModel`].
//! - [`camera`]: [`CameraModel`], the tracker's two-part model — a 3×4 view matrix per view plus a
//!   25×25 deviation table (§5.1), with projection, back-projection and JSON files.
//!
//! CONTRACT (fixed; other modules use these names): [`ViewId`], [`NUM_VIEWS`], [`NUM_LENSES`],
//! [`NUM_LEPDS`]. Everything else in this module is owned by the `ball` work.

/// Number of sensor-lens views: 6 primary + 5 secondary through the top lens + 3 secondary
/// through each of the other five lenses (§4.1).
pub const NUM_VIEWS: usize = 26;
/// Lenses, in the six upper faces of the dodecahedron.
pub const NUM_LENSES: usize = 6;
/// LEPDs, on the insides of the six lower faces.
pub const NUM_LEPDS: usize = 6;

/// Index of one of the 26 views, `0..NUM_VIEWS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
pub struct ViewId(pub u8);

pub mod calibrate;
pub mod camera;
pub mod geometry;
pub mod optics;

pub use camera::{CameraModel, TABLE_NODES};
pub use geometry::{HiBall, Lens, Lepd, View};
pub use optics::{Image, LepdImages, TrueOptics};
