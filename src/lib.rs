//! inflink: vision-based proprioception for inflatable robot links.
//!
//! A stereo infrared camera at the base of an inflatable link looks at rings painted inside
//! it; inflink turns its images into the link's state. This library holds every part of that
//! path — frames and recordings, the simulator that makes ground truth, and (as they land)
//! vision, estimation and the daemon. The `inflink` binary is thin glue over it.
//!
//! Conventions (shared/design.md section 5): metres, radians, integer nanoseconds; the link
//! frame has its origin at the base centre, `z` along the undeformed axis, `x` right and `y`
//! up as seen by the camera looking along `+z`; image coordinates are in [`camera`].

#![deny(missing_docs)]
#![deny(unsafe_code)]

pub mod camera;
pub mod config;
pub mod daemon;
pub mod estimate;
pub mod frame;
pub mod geometry;
pub mod outfile;
pub mod pipeline;
pub mod recording;
pub mod sim;
pub mod source;
pub mod uvc;
pub mod vision;
