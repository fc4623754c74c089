//! A site: what a real installation keeps on disk, in one directory (the ceiling's layout, each
//! ball's bench calibration (§5.1), the learned LED database (§5.4), the tuning, and every
//! tracker, acquisition and server option), described by its `site.toml`.
//!
//! ```text
//! mysite/
//!   site.toml              the description below
//!   layout.toml            the ceiling layout (format: hiball_models::ceiling::layout)
//!   cameras/head.json      each ball's bench calibration (camera model, §5.1)
//!   tuning.json            optional: tuned filter settings (hiball tune)
//!   leds.json              the current LED database (§5.4; absent until the first save)
//!   leds.history/          the last few LED databases it replaced
//!   leds.rejected-*.json   candidates the consistency check found worse, kept aside
//! ```
//!
//! Every key of `site.toml` is documented in `crates/hiball-io/data/example_site.toml`. The
//! file is parsed with `deny_unknown_fields` and the TOML parser's spans, so every error names
//! the file, the line and the key, as the layout file does. Loading ([`Site::load`]) checks
//! every file the site names before anything runs: the layout, each ball's camera model (its
//! identity must be that ball's unit: a calibration for another ball is refused), the tuning
//! file, and the LED database when there is one (its identity must be this site's ceiling and
//! simulated seed; a truncated or damaged map is refused). Nothing is written by loading.
//!
//! Layering: an io-layer module; it depends on the models (`ceiling`, `ball`) and the tracking
//! options (`filter`, `tracker`, `acquire`), never on the simulator or the server.

pub mod store;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::Spanned;

use hiball_tracking::acquire::AcquireParams;
use hiball_models::ball::CameraModel;
use hiball_models::ceiling::Ceiling;
use hiball_tracking::filter::LedDatabase;
use hiball_models::identity::{self, FileIdentity};
use hiball_tracking::tracker::TrackerConfig;
use hiball_models::{Error, Result};

pub use store::{Assessment, LedStore, LedStoreOptions, Offer};

/// The site description's file name inside a site directory.
pub const SITE_FILE: &str = "site.toml";
/// The built-in UNC lab as a layout reference (`layout = "builtin:unc"`).
pub const BUILTIN_UNC: &str = "builtin:unc";
/// Largest `site.toml` read, bytes (it is a short text file; anything larger is a mistake).
pub const MAX_SITE_FILE_BYTES: u64 = 1 << 20;
/// Most HiBalls one CIB serves (§4.3).
pub const MAX_BALLS: usize = 4;

/// The server's options (`[server]`): where VRPN and the live viewer listen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServerOptions {
    /// IPv4 address to bind. Default `127.0.0.1` (this machine only).
    pub host: String,
    /// VRPN TCP and UDP port (0 picks a free one). Default 3883, VRPN's own.
    pub vrpn_port: u16,
    /// The VRPN device name. Default `Tracker0`.
    pub vrpn_device: String,
    /// The live viewer's HTTP/WebSocket port (0 picks a free one). Default 8080.
    pub http_port: u16,
    /// Serve the live viewer at all. Default `true`.
    pub viewer: bool,
    /// Viewer pose messages per ball per second. Default 60.
    pub display_rate_hz: f64,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            host: Self::DEFAULT_HOST.into(),
            vrpn_port: Self::DEFAULT_VRPN_PORT,
            vrpn_device: Self::DEFAULT_VRPN_DEVICE.into(),
            http_port: Self::DEFAULT_HTTP_PORT,
            viewer: true,
            display_rate_hz: Self::DEFAULT_DISPLAY_RATE_HZ,
        }
    }
}

/// The server's defaults, stated once: the server's own configurations (`VrpnConfig`,
/// `WebConfig`, `FeedConfig`) take them from here, so a site that leaves `[server]` out serves
/// exactly as the server does by default.
impl ServerOptions {
    /// This machine only.
    pub const DEFAULT_HOST: &'static str = "127.0.0.1";
    /// VRPN's registered port (TCP and UDP).
    pub const DEFAULT_VRPN_PORT: u16 = 3883;
    /// The device name stock VRPN clients ask for first.
    pub const DEFAULT_VRPN_DEVICE: &'static str = "Tracker0";
    /// The customary unprivileged HTTP port.
    pub const DEFAULT_HTTP_PORT: u16 = 8080;
    /// Viewer pose messages per ball per second: a display's refresh rate.
    pub const DEFAULT_DISPLAY_RATE_HZ: f64 = 60.0;
}

/// A simulated site's lab (`[simulation]`): present when the site stands for the simulated lab
/// rather than real hardware.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationOptions {
    /// Seed of the simulated lab: its LED installation error and its units' optics.
    pub seed: u64,
    /// True LED installation error per axis, metres (`None`: the lab's default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub led_error_sigma_m: Option<f64>,
}

/// One ball of the site (`[[ball]]`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SiteBall {
    /// Its name (VRPN sensors follow the order of the balls).
    pub name: String,
    /// Its unit (a serial number; `sim-seed<S>-ball<I>` for a simulated unit).
    pub unit: String,
    /// Its bench calibration file, resolved against the site directory.
    pub camera: PathBuf,
    /// The motion of a simulated ball (a built-in path name or a TUM file), when given.
    pub path: Option<String>,
    /// Its camera model, loaded and checked.
    #[serde(skip)]
    pub camera_model: CameraModel,
}

/// A loaded and checked site (see the module docs).
#[derive(Debug, Clone)]
pub struct Site {
    /// The site directory.
    pub dir: PathBuf,
    /// Its `site.toml`.
    pub file: PathBuf,
    /// Its name.
    pub name: String,
    /// The layout reference as written (a path relative to the site, or [`BUILTIN_UNC`]).
    pub layout: String,
    /// The layout file, resolved (`None` for the built-in lab).
    pub layout_file: Option<PathBuf>,
    /// The ceiling.
    pub ceiling: Ceiling,
    /// The balls, in VRPN sensor order.
    pub balls: Vec<SiteBall>,
    /// The tuning file, resolved, when the site has one.
    pub tuning: Option<PathBuf>,
    /// The tracker configuration: the defaults, then the tuning file's values, then `[tracker]`.
    pub tracker: TrackerConfig,
    /// Acquisition's options (`[acquire]` over the defaults).
    pub acquire: AcquireParams,
    /// The server's options.
    pub server: ServerOptions,
    /// The LED database store's options (`[leds]`).
    pub leds: LedStoreOptions,
    /// The simulated lab, for a simulated site.
    pub simulation: Option<SimulationOptions>,
    /// The identity of the site's ceiling files (layout digest, simulated seed).
    pub identity: FileIdentity,
    /// Notes found while loading (e.g. an LED database without identity), each naming its file.
    pub warnings: Vec<String>,
}

// ---------------------------------------------------------------------------------------------
// The file as serde sees it.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSite {
    version: Option<Spanned<i64>>,
    name: Option<Spanned<String>>,
    layout: Spanned<String>,
    tuning: Option<Spanned<String>>,
    #[serde(default)]
    ball: Vec<Spanned<RawBall>>,
    #[serde(default)]
    server: Option<Spanned<ServerOptions>>,
    #[serde(default)]
    leds: Option<Spanned<LedStoreOptions>>,
    #[serde(default)]
    simulation: Option<Spanned<SimulationOptions>>,
    #[serde(default)]
    tracker: Option<Spanned<TrackerConfig>>,
    #[serde(default)]
    acquire: Option<Spanned<AcquireParams>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBall {
    name: Spanned<String>,
    unit: Spanned<String>,
    camera: Spanned<String>,
    path: Option<Spanned<String>>,
}

struct Ctx<'a> {
    src: &'a str,
    file: String,
}

impl Ctx<'_> {
    fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.src.len());
        self.src.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
    }
    fn err(&self, span: std::ops::Range<usize>, msg: impl Into<String>) -> Error {
        Error::parse(&self.file, self.line_of(span.start), msg)
    }
}

fn valid_name(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(ch) if ch.is_ascii_alphabetic()) && s.len() <= 32 && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
}

/// Merge `over` into `base` key by key (tables recursively).
fn merge_json(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge_json(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

/// A site file name (relative to the site; no `..`, not absolute), resolved against `dir`.
fn site_relative(ctx: &Ctx<'_>, dir: &Path, key: &str, v: &Spanned<String>) -> Result<PathBuf> {
    let rel = Path::new(v.get_ref());
    if v.get_ref().is_empty() {
        return Err(ctx.err(v.span(), format!("`{key}` is empty")));
    }
    if rel.is_absolute() || rel.components().any(|c| matches!(c, std::path::Component::ParentDir)) {
        return Err(ctx.err(v.span(), format!("`{key}` = {:?}: site files are named relative to the site directory, without `..`", v.get_ref())));
    }
    Ok(dir.join(rel))
}

/// The file's text, bounded in size, UTF-8 (`hiball_models::files::read_text`).
fn read_bounded(path: &Path, max_bytes: u64, what: &str) -> Result<String> {
    hiball_models::files::read_text(path, what, max_bytes)
}

impl Site {
    /// Load and check the site in `dir` (see the module docs). Errors name the file, the line
    /// and the key; nothing is written.
    pub fn load(dir: impl AsRef<Path>) -> Result<Site> {
        let dir = dir.as_ref().to_path_buf();
        if !dir.is_dir() {
            return Err(Error::invalid("site directory", format!("{} does not exist (hiball site init DIR makes one)", dir.display())));
        }
        let file = dir.join(SITE_FILE);
        if !file.is_file() {
            return Err(Error::invalid("site directory", format!("{} has no {SITE_FILE} (hiball site init DIR makes one)", dir.display())));
        }
        let src = read_bounded(&file, MAX_SITE_FILE_BYTES, SITE_FILE)?;
        Site::parse(&src, &file, &dir)
    }

    /// Parse a site description `src` (read from `file`) whose files live in `dir`.
    pub fn parse(src: &str, file: &Path, dir: &Path) -> Result<Site> {
        let ctx = Ctx { src, file: file.display().to_string() };
        let raw: RawSite = toml::from_str(src).map_err(|e| {
            let line = e.span().map(|s| ctx.line_of(s.start)).unwrap_or(0);
            let mut msg = e.message().trim().to_string();
            // Name the key when the parser's message does not ("duplicate key", "invalid
            // type: ..."): the key of the `key = value` line the error is on, else the text.
            if let Some(span) = e.span() {
                let line_start = src[..span.start.min(src.len())].rfind('\n').map(|i| i + 1).unwrap_or(0);
                let line_text = src[line_start..].lines().next().unwrap_or("");
                let key = line_text.split_once('=').map(|(k, _)| k.trim()).filter(|k| !k.is_empty() && !k.starts_with('[') && !k.starts_with('#'));
                let text = src.get(span).map(str::trim).filter(|t| !t.is_empty() && t.len() <= 60 && !t.contains('\n'));
                if let Some(name) = key.or(text) {
                    if !msg.contains(name) {
                        msg = format!("`{name}`: {msg}");
                    }
                }
            }
            Error::parse(&ctx.file, line, msg)
        })?;
        if let Some(v) = &raw.version {
            if *v.get_ref() != 1 {
                return Err(ctx.err(v.span(), format!("`version` must be 1 (the only site format), got {}", v.get_ref())));
            }
        }
        let name = raw.name.as_ref().map(|n| n.get_ref().clone()).unwrap_or_else(|| dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "site".into()));

        // The ceiling.
        let (ceiling, layout_file) = if raw.layout.get_ref() == BUILTIN_UNC {
            (Ceiling::unc_default(), None)
        } else {
            let path = site_relative(&ctx, dir, "layout", &raw.layout)?;
            if !path.is_file() {
                return Err(ctx.err(raw.layout.span(), format!("`layout`: {} does not exist", path.display())));
            }
            (Ceiling::from_file(&path)?, Some(path))
        };
        let simulation = raw.simulation.as_ref().map(|s| s.get_ref().clone());
        if let (Some(s), Some(span)) = (&simulation, raw.simulation.as_ref().map(|s| s.span())) {
            if let Some(v) = s.led_error_sigma_m {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(ctx.err(span, format!("[simulation] `led_error_sigma_m` must be finite and >= 0, got {v}")));
                }
            }
        }
        let sim_seed = simulation.as_ref().map(|s| s.seed);
        let site_identity = FileIdentity::for_ceiling(&ceiling, sim_seed);

        // The balls and their calibrations.
        if raw.ball.is_empty() {
            return Err(ctx.err(raw.layout.span(), "the site has no [[ball]]: add one per HiBall (name, unit, camera)"));
        }
        if raw.ball.len() > MAX_BALLS {
            return Err(ctx.err(raw.ball[MAX_BALLS].span(), format!("{} balls: a CIB serves 1 to {MAX_BALLS} (§4.3)", raw.ball.len())));
        }
        let mut balls = Vec::new();
        for (i, b) in raw.ball.iter().enumerate() {
            let b = b.get_ref();
            let n = b.name.get_ref();
            if !valid_name(n) {
                return Err(ctx.err(b.name.span(), format!("[[ball]] {i}: `name` {n:?} must be a letter then up to 31 letters, digits, '_' or '-'")));
            }
            if balls.iter().any(|o: &SiteBall| &o.name == n) {
                return Err(ctx.err(b.name.span(), format!("[[ball]] {i}: `name` {n:?} is used twice")));
            }
            if b.unit.get_ref().trim().is_empty() {
                return Err(ctx.err(b.unit.span(), format!("[[ball]] {n:?}: `unit` is empty")));
            }
            let camera = site_relative(&ctx, dir, "camera", &b.camera)?;
            if !camera.is_file() {
                return Err(ctx.err(b.camera.span(), format!("[[ball]] {n:?}: `camera`: the calibration file {} does not exist (hiball calibrate --out FILE makes one)", camera.display())));
            }
            let text = read_bounded(&camera, hiball_models::files::MAX_CONFIG_BYTES, "camera file")?;
            let camera_name = camera.display().to_string();
            let model = CameraModel::from_json(&text, &camera_name)?;
            let found = identity::from_json_document(&text, &camera_name)?;
            let expected = FileIdentity::for_unit(b.unit.get_ref(), sim_seed);
            match &found {
                None => {}
                Some(f) => {
                    // Inside a site a calibration for another unit is a mistake, not a choice.
                    if let Some(w) = identity::check(Some(f), &expected, &camera_name, "camera model")?.into_iter().next() {
                        return Err(ctx.err(b.camera.span(), format!("[[ball]] {n:?}: `camera`: {w}")));
                    }
                }
            }
            balls.push(SiteBall { name: n.clone(), unit: b.unit.get_ref().clone(), camera, path: b.path.as_ref().map(|p| p.get_ref().clone()), camera_model: model });
        }
        let mut warnings = Vec::new();
        for b in &raw.ball {
            let b = b.get_ref();
            let camera = dir.join(b.camera.get_ref());
            if let Ok(text) = read_bounded(&camera, hiball_models::files::MAX_CONFIG_BYTES, "camera file") {
                if matches!(identity::from_json_document(&text, ""), Ok(None)) {
                    warnings.push(format!("{}: this camera model records no identity (written by an older version); loaded without checking which unit it belongs to", camera.display()));
                }
            }
        }

        // The tracker: defaults, then the tuning, then [tracker].
        let mut tracker_json = serde_json::to_value(TrackerConfig::default()).expect("tracker config serialises");
        let tuning = match &raw.tuning {
            None => None,
            Some(t) => {
                let path = site_relative(&ctx, dir, "tuning", t)?;
                if !path.is_file() {
                    return Err(ctx.err(t.span(), format!("`tuning`: {} does not exist", path.display())));
                }
                let text = read_bounded(&path, hiball_models::files::MAX_CONFIG_BYTES, "tuning file")?;
                let pname = path.display().to_string();
                hiball_models::files::check_json(&text, &pname, "tuning file")?;
                let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::parse(&pname, e.line(), format!("not valid JSON: {e}")))?;
                if doc.get("format").and_then(|f| f.as_str()) != Some("hiball-tuning") {
                    return Err(Error::parse(&pname, 1, "not a tuning file (format must be \"hiball-tuning\")"));
                }
                let frag = doc.get("tracker").cloned().ok_or_else(|| Error::parse(&pname, 1, "the tuning file has no \"tracker\" object"))?;
                merge_json(&mut tracker_json, frag);
                serde_json::from_value::<TrackerConfig>(tracker_json.clone()).map_err(|e| Error::parse(&pname, 0, format!("\"tracker\": {e}")))?;
                Some(path)
            }
        };
        if raw.tracker.is_some() {
            // `raw.tracker` was parsed as a whole TrackerConfig (so an unknown key or a wrong type
            // already named its line); merge only the keys the file gives over the tuning.
            let table: toml::Table = toml::from_str(src).map_err(|e| Error::parse(&ctx.file, 0, e.message().to_string()))?;
            if let Some(over) = table.get("tracker") {
                let over_json = serde_json::to_value(over).map_err(|e| Error::parse(&ctx.file, 0, format!("[tracker]: {e}")))?;
                merge_json(&mut tracker_json, over_json);
            }
        }
        let tracker: TrackerConfig = serde_json::from_value(tracker_json).map_err(|e| Error::parse(&ctx.file, 0, format!("[tracker]: {e}")))?;
        tracker.lock.validate().map_err(|e| ctx.err(raw.tracker.as_ref().map(|t| t.span()).unwrap_or(0..0), format!("[tracker.lock]: {e}")))?;
        tracker.multiple_model.validate().map_err(|e| ctx.err(raw.tracker.as_ref().map(|t| t.span()).unwrap_or(0..0), format!("[tracker.multiple_model]: {e}")))?;
        let acquire = raw.acquire.as_ref().map(|a| a.get_ref().clone()).unwrap_or_default();
        if let Some(a) = &raw.acquire {
            acquire.validate().map_err(|e| ctx.err(a.span(), format!("[acquire]: {e}")))?;
        }
        let server = raw.server.as_ref().map(|s| s.get_ref().clone()).unwrap_or_default();
        if let Some(s) = &raw.server {
            if server.host.parse::<std::net::Ipv4Addr>().is_err() {
                return Err(ctx.err(s.span(), format!("[server] `host` {:?} is not an IPv4 address", server.host)));
            }
            if !(server.display_rate_hz.is_finite() && server.display_rate_hz > 0.0) {
                return Err(ctx.err(s.span(), format!("[server] `display_rate_hz` must be finite and > 0, got {}", server.display_rate_hz)));
            }
            if server.vrpn_device.is_empty() {
                return Err(ctx.err(s.span(), "[server] `vrpn_device` is empty"));
            }
        }
        let leds = raw.leds.as_ref().map(|l| l.get_ref().clone()).unwrap_or_default();
        if let Some(l) = &raw.leds {
            leds.validate().map_err(|e| ctx.err(l.span(), format!("[leds]: {e}")))?;
        }

        let site = Site { dir: dir.to_path_buf(), file: file.to_path_buf(), name, layout: raw.layout.get_ref().clone(), layout_file, ceiling, balls, tuning, tracker, acquire, server, leds, simulation, identity: site_identity, warnings };
        // The LED database, when there is one: checked now so that a damaged map stops the run
        // before it starts.
        let mut site = site;
        if let Some((_, w)) = site.load_led_database()? {
            site.warnings.extend(w);
        }
        Ok(site)
    }

    /// The current LED database's path.
    pub fn led_database_path(&self) -> PathBuf {
        self.dir.join(&self.leds.file)
    }

    /// The current LED database, checked against the site (`None` when there is none yet), and
    /// the warnings. Another ceiling's map, or another simulated seed's, is refused.
    pub fn load_led_database(&self) -> Result<Option<(LedDatabase, Vec<String>)>> {
        let path = self.led_database_path();
        if !path.exists() {
            return Ok(None);
        }
        let name = path.display().to_string();
        let text = read_bounded(&path, store::MAX_LED_DATABASE_BYTES, "LED database")?;
        let (db, warnings) = LedDatabase::from_json_for(&text, &name, &self.identity, Some(self.ceiling.len()))?;
        // Inside a site the map must be this installation's: a seed warning is an error here.
        if let Some(w) = warnings.iter().find(|w| w.contains("seed") && !w.contains("no identity")) {
            return Err(Error::invalid(&name, w.trim_start_matches(&format!("{name}: ")).to_string()));
        }
        Ok(Some((db, warnings)))
    }

    /// The LED database store of this site ([`LedStore`]).
    pub fn led_store(&self) -> Result<LedStore> {
        LedStore::open(&self.dir, self.leds.clone(), self.identity.clone(), self.ceiling.len())
    }

    /// A one-line-per-item summary as JSON (for `hiball site show` and the Python binding).
    pub fn summary_json(&self) -> serde_json::Value {
        let leds = self.led_database_path();
        serde_json::json!({
            "dir": self.dir.display().to_string(),
            "file": self.file.display().to_string(),
            "name": self.name,
            "layout": self.layout,
            "layout_file": self.layout_file.as_ref().map(|p| p.display().to_string()),
            "ceiling": { "name": self.ceiling.name(), "leds": self.ceiling.len(), "height_m": self.ceiling.height_m(), "layout_digest": self.identity.layout_digest },
            "balls": self.balls.iter().map(|b| serde_json::json!({ "name": b.name, "unit": b.unit, "camera": b.camera.display().to_string(), "path": b.path })).collect::<Vec<_>>(),
            "tuning": self.tuning.as_ref().map(|p| p.display().to_string()),
            "tracker": self.tracker,
            "acquire": self.acquire,
            "server": self.server,
            "leds": { "options": self.leds, "file": leds.display().to_string(), "exists": leds.exists() },
            "simulation": self.simulation,
            "identity": self.identity,
            "warnings": self.warnings,
        })
    }
}
