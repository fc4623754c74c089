//! Publishing the tracker's estimates to applications (paper §6.1: the HiBall was read through
//! VRPN in daily use) and to a live view in the browser.
//!
//! - [`wire`] — the VRPN 07.xx message layer: cookie, framing, descriptions, the UDP connection
//!   request, ping/pong, `vrpn_Tracker` reports. Pure functions, no I/O.
//! - [`vrpn`] — [`VrpnServer`]: TCP and UDP on one port, both connection modes, on its own
//!   tokio runtime (one thread, a task per client), bounded per-client queues, `publish` from
//!   the tracking loop.
//! - [`web`] — [`WebServer`]: HTTP and WebSocket on one port, on tokio with hyper and axum;
//!   the viewer's page compiled in (`viewer/`), `broadcast` of text messages to bounded
//!   per-client queues, `Host`/`Origin` checks and bounded connections.
//! - [`feed`] — [`ViewerFeed`]: the JSON messages the viewer reads (scene, poses at the
//!   display rate, LED confidence, noise and error).
//! - [`serve`](mod@serve) — the sinks ([`VrpnSink`], [`RecorderSink`]) that the product loop
//!   ([`hiball_tracking::session`]) hands every estimate, and [`serve()`], the loop in real time over any
//!   [`hiball_models::device::Hardware`] with VRPN and an optional recording.
//!
//! - [`foxglove`](mod@foxglove) — [`FoxgloveServer`] and [`FoxgloveSink`]: the live Foxglove
//!   output (the Foxglove SDK's WebSocket server), publishing the Foxglove channels a recording
//!   holds.
//!
//! The server sits at the end of the pipeline: it may use tracker, device and recording types,
//! never the simulator; nothing depends on it.
//! This crate (`hiball_server`, `hiball::server` through the facade) names only the models,
//! tracking and io crates as dependencies, so the build refuses a use of the simulator.

pub mod feed;
pub mod foxglove;
pub mod led_store;
pub mod serve;
pub mod vrpn;
pub mod web;
pub mod wire;

pub use feed::{FeedConfig, ViewerFeed};
pub use foxglove::{FoxgloveServer, FoxgloveSink};
pub use led_store::{LedStoreReport, LedStoreSink, SiteCamerasSink};
pub use serve::{predicted_report, serve, serve_recorded, tracker_report, EstimateSink, RecorderSink, ServeSummary, SessionOptions, Step, VrpnSink, PREDICTED_SENSOR_OFFSET};
pub use vrpn::{ClientMode, ClientStats, ServerStats, TrackerReport, VrpnConfig, VrpnServer, DEFAULT_PORT};
pub use web::{WebConfig, WebServer, WebStats, DEFAULT_HTTP_PORT, WS_PATH};
