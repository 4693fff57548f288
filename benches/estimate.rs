//! Per-frame cost of estimation (features to bending curve, tip and contact) on the bundled
//! `contact` recording's markers, one thread.
//!
//! `cargo bench --bench estimate`. The model is trained here on the bundled `multi` recording
//! with a small search (the network sizes are those of a full training: the whole-link
//! networks always have the same size).

use criterion::{Criterion, criterion_group, criterion_main};
use inflink::estimate::TrainParams;
use inflink::estimate::contact::ContactScratch;
use inflink::estimate::dataset::Dataset;
use inflink::estimate::model::{Model, TrainOptions};
use inflink::estimate::whole::Scratch;
use std::hint::black_box;
use std::path::Path;

fn estimate(c: &mut Criterion) {
    let rec = |n: &str| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("recordings")
            .join(n)
    };
    let train = Dataset::load(
        &[rec("stereo-multi.mcap"), rec("stereo-contact.mcap")],
        None,
        &mut || {},
    )
    .unwrap();
    let o = TrainOptions {
        seed: 1,
        hidden_max: 10,
        restarts: 1,
        params: TrainParams {
            epochs: 20,
            ..TrainParams::default()
        },
        threads: 2,
    };
    let model = Model::train(&train, &o, &|| {}).unwrap();
    let test = Dataset::load(&[rec("stereo-contact.mcap")], None, &mut || {}).unwrap();
    let (g, cal) = (&test.geometry, &test.calibration);
    let (mut buf, mut sc) = (Scratch::default(), ContactScratch::default());
    let contact = &model.contact[1];
    let mut k = 0;
    c.bench_function(
        "estimation per stereo frame (inflink bending + contact)",
        |b| {
            b.iter(|| {
                let f = &test.frames[k % test.frames.len()];
                k += 1;
                // As the pipeline does it: the contact from the bend, then the bend refitted
                // and the direction read again when a contact is reported.
                let mut w = model.whole.estimate(cal, &f.eyes, g, &mut buf);
                let mut e = contact.estimate_observed(&cal.eyes, f, g, &w.curve, &mut sc);
                contact.refine(&model.whole, &mut buf, &mut w, g, &mut e, &mut sc);
                black_box((w, e));
            })
        },
    );
    let stereo = model
        .net(inflink::estimate::paper::PaperNet::Stereo)
        .unwrap();
    let (mut pts, mut scratch) = (Vec::new(), Vec::new());
    c.bench_function(
        "estimation per stereo frame (paper's NN Stereo + Algorithm 2)",
        |b| {
            b.iter(|| {
                let f = &test.frames[k % test.frames.len()];
                k += 1;
                let c = stereo
                    .net
                    .estimate(&stereo.mlp, &f.eyes, g, &mut scratch, &mut pts);
                black_box(model.contact[0].estimate_observed(&cal.eyes, f, g, &c, &mut sc));
            })
        },
    );
}

criterion_group!(benches, estimate);
criterion_main!(benches);
