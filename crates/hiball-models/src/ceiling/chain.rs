//! LED addressing and the panel daisy chain (paper §4.2, §4.3).
//!
//! The CIB has four ceiling ports (§4.3). On each port the panels are daisy-chained, and
//! "panel-selection encoding is position (rather than device) dependent. Operational commands
//! are presented to the first panel of the daisy chain. At each panel, if the panel-select code
//! is zero, the controller decodes and executes the operation; otherwise, it decrements the
//! panel-select code and passes it along to the next panel" (§4.2). An LED's address is therefore
//! (port, panel-select code = its panel's position on that port's chain, LED on the panel).
//! [`PanelChain::execute`] runs that rule hop by hop, exactly as the hardware would.

use super::{LedId, Panel};
use crate::{Error, Result};

/// Ceiling ports on the CIB: "four ceiling ports allowing interleaving of ceiling panels"
/// (§4.3).
pub const NUM_PORTS: usize = 4;

/// The hardware address of one LED (§4.2).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub struct LedAddress {
    /// Ceiling port on the CIB, `0..4` (§4.3).
    pub port: u8,
    /// Panel-select code: how many panels the command passes before it is executed, i.e. the
    /// panel's position on the port's daisy chain counted from the CIB (0 = first panel).
    pub panel_code: u16,
    /// Which LED of the panel, `0..32` (`8·strip + position along the strip`).
    pub led: u8,
}

impl std::fmt::Display for LedAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "port {} code {} LED {}",
            self.port, self.panel_code, self.led
        )
    }
}

/// What one controller does with an incoming command (§4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChainStep {
    /// The code was zero: this controller decodes the LED-select field and energises the LED.
    Execute,
    /// The code was non-zero: pass the command to the next controller with this (decremented)
    /// code.
    PassOn(u16),
}

/// The daisy chain on one ceiling port: its controllers in order from the CIB.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PanelChain {
    port: u8,
    panels: Vec<u32>,
}

impl PanelChain {
    /// An empty chain on `port`.
    pub(crate) fn new(port: u8) -> Self {
        PanelChain {
            port,
            panels: Vec::new(),
        }
    }

    /// Append a controller (by its index in the ceiling's panel list) to the end of the chain;
    /// returns its position, the panel-select code that will reach it.
    pub(crate) fn push(&mut self, panel: u32) -> usize {
        self.panels.push(panel);
        self.panels.len() - 1
    }

    /// The port this chain is on.
    pub fn port(&self) -> u8 {
        self.port
    }

    /// Indices (into [`super::Ceiling::panels`]) of the controllers, in chain order from the CIB.
    pub fn panels(&self) -> &[u32] {
        &self.panels
    }

    /// Number of controllers on the chain.
    pub fn len(&self) -> usize {
        self.panels.len()
    }

    /// Whether no controller is on this port.
    pub fn is_empty(&self) -> bool {
        self.panels.is_empty()
    }

    /// Deliver a command with `panel_code` and LED-select `led` to this chain and return the LED
    /// it energises — by the hardware's rule, not by table lookup: the command enters the first
    /// controller; each controller that sees a non-zero code decrements it and passes the
    /// command on; the one that sees zero decodes `led` (§4.2). `panels` is the ceiling's panel
    /// list.
    ///
    /// Errors: [`Error::Invalid`] when the command falls off the end of the chain (the code is
    /// `>=` the chain's length) or the executing controller has no LED `led`.
    pub fn execute(&self, panels: &[Panel], panel_code: u16, led: u8) -> Result<LedId> {
        let mut code = panel_code;
        for &p in &self.panels {
            let panel = panels.get(p as usize).ok_or_else(|| {
                Error::invalid(
                    "panel chain",
                    format!("port {} lists panel {p}, which does not exist", self.port),
                )
            })?;
            match panel.receive(code) {
                ChainStep::Execute => return panel.decode(led),
                ChainStep::PassOn(next) => code = next,
            }
        }
        Err(Error::invalid(
            "LED address",
            format!(
                "panel-select code {panel_code} on port {} runs past the end of its daisy chain, which has {} panel{} (codes 0..{})",
                self.port,
                self.panels.len(),
                if self.panels.len() == 1 { "" } else { "s" },
                self.panels.len()
            ),
        ))
    }
}
