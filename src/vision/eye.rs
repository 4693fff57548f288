//! One eye image in, identified markers out: optional CLAHE, Otsu, tracing, identification.

use super::binary::BinaryImage;
use super::clahe::Clahe;
use super::markers::{EyeMarkers, Identifier, RingModel};
use super::moments::ThirdMoments;
use super::otsu::{histogram, otsu_threshold};
use super::trace::Tracer;
use crate::camera::EyeCalibration;
use crate::geometry::LinkGeometry;
use std::cell::RefCell;

/// Binarisation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Binarisation {
    /// CLAHE clip limit before Otsu, or `None` for plain Otsu (uniform light).
    pub clahe_clip: Option<f64>,
}

/// Processes one eye's images frame after frame, keeping its buffers.
#[derive(Debug, Clone)]
pub struct EyeProcessor {
    width: usize,
    height: usize,
    clahe: Option<Clahe>,
    equalised: Vec<u8>,
    binary: BinaryImage,
    threshold: u8,
    tracer: Tracer,
    /// Whether to trace every boundary's points, not only find the boundaries.
    every_boundary: bool,
    /// The points of the one boundary asked for by [`EyeProcessor::edge_third_moments`].
    edge_points: RefCell<Vec<(u32, u32)>>,
    identifier: Identifier,
    model: RingModel,
}

impl EyeProcessor {
    /// A processor for images from `eye` of a link with geometry `g`.
    pub fn new(eye: &EyeCalibration, g: &LinkGeometry, b: Binarisation) -> Self {
        let (w, h) = (eye.width as usize, eye.height as usize);
        // Room for far more structure than a frame of the link has (a few hundred boundaries,
        // tens of thousands of boundary points), so that frame after frame allocates nothing.
        let boundaries = (w * h / 64).max(256);
        let mut tracer = Tracer::new();
        tracer.reserve(w, h, boundaries, w * h / 2);
        let mut identifier = Identifier::new();
        identifier.reserve(boundaries, g.rings.len());
        // A ring's edge is about its bounding box's perimeter: the image's at most. (A longer
        // one grows the buffer once.)
        let edge_points = RefCell::new(Vec::with_capacity(4 * (w + h)));
        Self {
            width: eye.width as usize,
            height: eye.height as usize,
            clahe: b.clahe_clip.map(|c| Clahe::new(c, 8, 8)),
            equalised: Vec::new(),
            binary: BinaryImage::new(),
            threshold: 0,
            tracer,
            every_boundary: false,
            edge_points,
            identifier,
            model: RingModel::new(eye, g),
        }
    }

    /// Traces the points of every boundary of each frame, so that [`EyeProcessor::tracer`]
    /// holds them all (for drawing them); the markers are the same.
    pub fn with_every_boundary(mut self) -> Self {
        self.every_boundary = true;
        self
    }

    /// Identifies the markers in one 8-bit image of the eye's size.
    ///
    /// # Panics
    /// If `pixels` is not `width * height` bytes.
    pub fn process(&mut self, pixels: &[u8]) -> &EyeMarkers {
        assert_eq!(pixels.len(), self.width * self.height, "eye image size");
        let src = match &mut self.clahe {
            Some(c) => {
                c.apply(pixels, self.width, self.height, &mut self.equalised);
                &self.equalised[..]
            }
            None => pixels,
        };
        self.threshold = otsu_threshold(&histogram(src));
        self.binary
            .threshold(src, self.width, self.height, self.threshold);
        // Identification reads only the boundaries' nesting and moments, which finding them
        // gives without walking one.
        if self.every_boundary {
            self.tracer.trace(&self.binary);
        } else {
            self.tracer.find(&self.binary);
        }
        self.identifier.identify(&self.tracer, &self.model)
    }

    /// The binary image of the last frame (1 = light).
    pub fn binary(&self) -> &BinaryImage {
        &self.binary
    }

    /// The Otsu threshold of the last frame.
    pub fn threshold(&self) -> u8 {
        self.threshold
    }

    /// Central third moments of edge `id` of the last frame (`2 r` the outer and `2 r + 1` the
    /// inner edge of ring `r`, from 0), about the edge polygon's centroid, in image pixels;
    /// `None` if that edge was not found. Computed on request from the edge's points, traced
    /// then: only the contact rule's peak edge needs them, and every edge's would cost a
    /// quarter of the vision stage.
    pub fn edge_third_moments(&self, id: usize) -> Option<ThirdMoments> {
        let b = self.identifier.edge_boundary(id / 2, id % 2 == 1)?;
        let boundary = self.tracer.boundaries().get(b)?;
        let centre = boundary.moments().centroid()?;
        if boundary.is_traced() {
            return Some(ThirdMoments::of_pixel_polygon(
                self.tracer.points(boundary),
                centre,
            ));
        }
        let mut points = self.edge_points.borrow_mut();
        self.tracer.trace_points(&self.binary, b, &mut points);
        Some(ThirdMoments::of_pixel_polygon(&points, centre))
    }

    /// The tracer holding the last frame's boundaries, with their points with
    /// [`EyeProcessor::with_every_boundary`] ([`crate::vision::Boundary::is_traced`]).
    pub fn tracer(&self) -> &Tracer {
        &self.tracer
    }
}
