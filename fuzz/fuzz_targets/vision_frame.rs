//! Any small gray image through binarisation, tracing and marker identification: it may find
//! nothing, but must not panic or loop; and the boundary moments found from the runs must be
//! those of the walked boundaries' points.
#![no_main]

use inflink::camera::Calibration;
use inflink::geometry::LinkGeometry;
use inflink::vision::{Binarisation, EyeProcessor, Moments, Tracer};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 3 {
        return;
    }
    // Two bytes of size, one of options, then the pixels (repeated to fill the image).
    let (w, h) = (usize::from(data[0] % 96) + 1, usize::from(data[1] % 64) + 1);
    let clahe = (data[2] & 1 == 1).then_some(f64::from(data[2] >> 1));
    let body = &data[3..];
    let pixels: Vec<u8> = if body.is_empty() {
        vec![0; w * h]
    } else {
        body.iter().copied().cycle().take(w * h).collect()
    };
    let mut eye = Calibration::stereo_default().eyes[0].clone();
    eye.width = w as u32;
    eye.height = h as u32;
    let mut p = EyeProcessor::new(
        &eye,
        &LinkGeometry::default(),
        Binarisation { clahe_clip: clahe },
    );
    let m = p.process(&pixels);
    assert_eq!(m.rings.len(), 12);
    let mut walked = Tracer::new();
    walked.trace(p.binary());
    let traced = walked.boundaries();
    let found = p.tracer().boundaries();
    assert_eq!(traced.len(), found.len());
    for (t, f) in traced.iter().zip(found) {
        assert_eq!(f.moments(), Moments::of_pixel_polygon(walked.points(t)));
    }
});
