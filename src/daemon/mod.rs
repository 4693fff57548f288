//! The daemon: capture and pipeline threads, the socket server, systemd integration.
//!
//! [`engine`] runs a source through the pipeline on two threads joined by lock-free rings of
//! preallocated buffers; [`server`] serves the states on a Unix socket with the protocol of
//! [`protocol`]; [`socket`] creates the socket file safely; [`notify`] talks to systemd.

pub mod engine;
pub mod notify;
pub mod protocol;
pub mod ring;
pub mod server;
pub mod socket;

pub use engine::{
    Engine, EngineOptions, FrameWait, Shared, SourceState, StateMsg, StatusEvent, Wake,
};
pub use notify::Notifier;
pub use server::{Server, ServerOptions};
