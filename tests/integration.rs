//! Integration tests: one binary (links once), a module per area.

mod util;

/// The simulator's images against independent geometry.
mod sim_geometry;

/// Recordings: round trips, crash-loss bound, damage.
mod recording_io;

/// The command line as a user meets it.
mod cli;

/// The bundled recordings.
mod bundled;

/// The reader against the Python `mcap` implementation and a Python-written file.
mod peer_mcap;

/// Vision against analytic shapes and naive references.
mod vision_shapes;

/// Vision against OpenCV and scikit-image.
mod vision_peer;

/// Marker identification on the bundled recordings against their truth.
mod vision_recordings;

/// The vision path allocates nothing per frame (installs a counting global allocator).
mod alloc_free;

/// Estimation: held-out scores and model and data errors.
mod estimation;

/// The engine against injected faults.
mod daemon_faults;

/// The daemon binary over its socket.
mod daemon_socket;

/// usbmon captures and V4L2 dumps: round trips and damage.
mod capture_import;

/// The usbmon files written, checked by Wireshark's tshark (ignored unless asked for).
mod capture_tshark;

/// Golden LinkState transcripts of the bundled recordings.
mod golden;
