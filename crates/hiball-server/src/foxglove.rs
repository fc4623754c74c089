//! A live Foxglove output (`hiball serve --foxglove-port N`): the Foxglove SDK's WebSocket
//! server (the Foxglove WebSocket protocol, subprotocol `foxglove.sdk.v1`, which the Foxglove app opens as "Foxglove
//! WebSocket"), publishing the channels a recording holds for a person
//! ([`hiball_io::record::scene`]): `/tf` (`foxglove.FrameTransform`, `world` → `ball<N>`),
//! `/hiball/ball<N>/pose` (`foxglove.PoseInFrame`), `/hiball/ball<N>/status`
//! (`hiball.BallStatus`, to plot σ and lock) and `/hiball/led_scene` (`foxglove.SceneUpdate`,
//! the LEDs coloured by autocalibration confidence). Poses and status go out at most every
//! [`RecorderOptions::foxglove_every_s`] per ball, the LED scene at the start and every
//! [`RecorderOptions::led_snapshot_every_s`], as in a recording.

use std::sync::Arc;

use foxglove::messages::{FrameTransform, PoseInFrame, SceneUpdate};
use foxglove::{Channel, ChannelBuilder, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use prost::Message as _;

use hiball_io::record::{proto, scene, RecorderOptions};
use hiball_models::{Error, Result};
use hiball_tracking::tracker::Tracker;

use crate::serve::{EstimateSink, SessionOptions, Step};

/// The Foxglove WebSocket server: started by [`FoxgloveServer::start`], stopped when dropped.
pub struct FoxgloveServer {
    ctx: Arc<Context>,
    handle: Option<WebSocketServerHandle>,
    port: u16,
}

impl std::fmt::Debug for FoxgloveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveServer").field("port", &self.port).finish()
    }
}

impl FoxgloveServer {
    /// Listen on `host:port` (port 0: any free port, see [`FoxgloveServer::port`]).
    pub fn start(host: &str, port: u16) -> Result<Self> {
        let ctx = Context::new();
        let handle = WebSocketServer::new()
            .name(concat!("hiball ", env!("CARGO_PKG_VERSION")))
            .bind(host, port)
            .context(&ctx)
            .start_blocking()
            .map_err(|e| Error::invalid(format!("--foxglove-port {port} on {host}"), format!("the Foxglove server could not start: {e}")))?;
        let port = handle.port();
        Ok(FoxgloveServer { ctx, handle: Some(handle), port })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }
}

impl Drop for FoxgloveServer {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().wait_blocking();
        }
    }
}

struct BallChannels {
    pose: Channel<PoseInFrame>,
    status: Arc<RawChannel>,
}

/// Publishes every step to a [`FoxgloveServer`] (see the module docs). The channels are made
/// at [`EstimateSink::begin`] and withdrawn when the sink is dropped.
pub struct FoxgloveSink<'a> {
    server: &'a FoxgloveServer,
    tf: Option<Channel<FrameTransform>>,
    led_scene: Option<Channel<SceneUpdate>>,
    balls: Vec<BallChannels>,
    decimator: scene::Decimator,
    scene_every_s: f64,
    next_scene_s: f64,
    design_sigma_m: f64,
    buf: Vec<u8>,
}

impl<'a> FoxgloveSink<'a> {
    /// A sink publishing on `server`, at the recorder's default rates.
    pub fn new(server: &'a FoxgloveServer) -> Self {
        let d = RecorderOptions::default();
        FoxgloveSink { server, tf: None, led_scene: None, balls: Vec::new(), decimator: scene::Decimator::new(d.foxglove_every_s), scene_every_s: d.led_snapshot_every_s, next_scene_s: f64::NEG_INFINITY, design_sigma_m: f64::NAN, buf: Vec::new() }
    }

    fn publish_scene(&mut self, tracker: &Tracker, t_s: f64, unix_ns: u64) {
        if let Some(c) = &self.led_scene {
            c.log_with_time(&scene::led_scene(tracker.led_database(), self.design_sigma_m, unix_ns), unix_ns);
        }
        self.next_scene_s = t_s + self.scene_every_s;
    }
}

fn unix_ns(t_unix_s: f64) -> u64 {
    let ns = (t_unix_s * 1e9).round();
    if ns.is_finite() && ns > 0.0 { ns.min(u64::MAX as f64) as u64 } else { 0 }
}

impl EstimateSink for FoxgloveSink<'_> {
    fn begin(&mut self, tracker: &Tracker, unix_from_sim_offset_s: f64, _opts: &SessionOptions, _notes: &serde_json::Value) -> Result<()> {
        let ctx = &self.server.ctx;
        self.tf = Some(ChannelBuilder::new(scene::TOPIC_TF).context(ctx).build::<FrameTransform>());
        self.led_scene = Some(ChannelBuilder::new(scene::TOPIC_LED_SCENE).context(ctx).build::<SceneUpdate>());
        self.design_sigma_m = tracker.config().led_sigma_m;
        for b in 0..tracker.num_balls() {
            let pose = ChannelBuilder::new(scene::topic_pose(b)).context(ctx).build::<PoseInFrame>();
            let status = ChannelBuilder::new(scene::topic_status(b))
                .context(ctx)
                .message_encoding("protobuf")
                .schema(Schema::new("hiball.BallStatus", "protobuf", proto::DESCRIPTOR_SET))
                .build_raw()
                .map_err(|e| Error::invalid("Foxglove channel", e.to_string()))?;
            self.balls.push(BallChannels { pose, status });
        }
        let t0_s = tracker.filter(0).map(|f| f.time_s()).unwrap_or(0.0);
        self.publish_scene(tracker, t0_s, unix_ns(t0_s + unix_from_sim_offset_s));
        Ok(())
    }

    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        let e = step.estimate;
        let ns = unix_ns(step.t_unix_s);
        let b = e.ball as usize;
        if let (Some(ch), Some(tf)) = (self.balls.get(b), &self.tf) {
            if self.decimator.due(b, e.t_s) {
                tf.log_with_time(&scene::frame_transform(e, ns), ns);
                ch.pose.log_with_time(&scene::pose_in_frame(e, ns), ns);
                self.buf.clear();
                scene::ball_status(e, step.tracker).encode(&mut self.buf).expect("a Vec grows to fit");
                ch.status.log_with_meta(&self.buf, foxglove::PartialMetadata { log_time: Some(ns) });
            }
        }
        if e.t_s >= self.next_scene_s {
            self.publish_scene(step.tracker, e.t_s, ns);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_on_a_free_port_and_stops_when_dropped() {
        let server = FoxgloveServer::start("127.0.0.1", 0).unwrap();
        let port = server.port();
        assert!(port > 0);
        assert!(std::net::TcpStream::connect(("127.0.0.1", port)).is_ok());
        drop(server);
        // The port is free again: a second server can take it (the listener closes as the
        // server's runtime winds down, so allow it a moment).
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        let again = loop {
            match FoxgloveServer::start("127.0.0.1", port) {
                Ok(s) => break s,
                Err(e) if std::time::Instant::now() < deadline => {
                    let _ = e;
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
                Err(e) => panic!("port {port} still taken 10 s after the server was dropped: {e}"),
            }
        };
        assert_eq!(again.port(), port);
    }

    #[test]
    fn a_bad_host_is_an_error_naming_the_option() {
        let e = FoxgloveServer::start("256.1.1.1", 0).unwrap_err().to_string();
        assert!(e.contains("--foxglove-port") && e.contains("256.1.1.1"), "{e}");
    }
}
