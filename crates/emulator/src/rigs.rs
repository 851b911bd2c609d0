//! Several rigs' nodes in one process: [`Rigs`] serves one node per rig block behind one pair
//! of buses, so that N rigs need two emulator processes, not 2·N.
//!
//! Rig `k` is the configured rig moved to block `k` ([`rig_config`]): its slaves' node IDs,
//! PDOs and SYNC COB-ID from [`protocol::catalogue::Catalogue::rig_block`], its own plant (and
//! encoder noise from seed `seed + k`), and its own plant-link ID
//! ([`protocol::plant_link::plant_state_id`], 0x010 + `k`). Each node sees the buses as if it
//! were alone: the control-bus frames its own receive filters accept, and its rig's plant
//! states as those of block 0.
//!
//! The truth travels on the plant link only ([`crate::TruthSource::Link`]): the in-process
//! sampling hub serves one plant, so the simulated rig serves one node per rig instead.
//! The module never interprets CANopen and never models the plant.

use std::fmt;
use std::time::Duration;

use bus::{Filter, Frame};
use embedded_can::{Id, StandardId};
use protocol::id::CobId;
use protocol::plant_link::{MAX_RIG_BLOCKS, PLANT_STATE_ID, plant_state_id, rig_block_of};
use rig::{Config, ConfigError};

use crate::node::{Node, NodeOutput};

/// The configuration of rig block `k` of `base`: the catalogue of block `k`, encoder seed
/// `seed + k`; block 0 is `base` itself.
///
/// # Errors
/// A block without a plant-link ID or outside the node-ID space, or a configuration that does
/// not validate, named with the block.
pub fn rig_config(base: &Config, k: usize) -> Result<Config, ConfigError> {
    let block = u8::try_from(k)
        .ok()
        .filter(|&b| b < MAX_RIG_BLOCKS)
        .ok_or_else(|| {
            ConfigError(format!(
                "rig block {k}: expected 0..{MAX_RIG_BLOCKS} (one plant-link ID each)"
            ))
        })?;
    let mut config = base.clone();
    config.catalogue = base
        .catalogue
        .rig_block(block)
        .map_err(|e| ConfigError(format!("rig block {k}: {e}")))?;
    config.encoders.seed = base.encoders.seed.wrapping_add(k as u64);
    config
        .validate()
        .map_err(|e| ConfigError(format!("rig block {k}: {}", e.0)))?;
    Ok(config)
}

/// What each rig's node reported, in block order.
#[derive(Debug, Clone, PartialEq)]
pub struct RigsReport<R>(pub Vec<R>);

impl<R: fmt::Display> fmt::Display for RigsReport<R> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0.as_slice() {
            [one] => one.fmt(f),
            all => {
                for (k, report) in all.iter().enumerate() {
                    if k > 0 {
                        f.write_str("; ")?;
                    }
                    write!(f, "rig {k}: {report}")?;
                }
                Ok(())
            }
        }
    }
}

/// One node per rig block, served as one node.
#[derive(Debug)]
pub struct Rigs<N> {
    nodes: Vec<N>,
    /// Each node's own control-bus filters, in block order.
    filters: Vec<Vec<Filter>>,
    /// What one inner call produced, before it is tagged with its block.
    scratch: NodeOutput,
}

impl<N: Node> Rigs<N> {
    /// Serve `nodes[k]` as rig block `k`.
    ///
    /// # Errors
    /// No node, or more than [`MAX_RIG_BLOCKS`] (the plant-link IDs).
    pub fn new(nodes: Vec<N>) -> Result<Rigs<N>, ConfigError> {
        if nodes.is_empty() || nodes.len() > usize::from(MAX_RIG_BLOCKS) {
            return Err(ConfigError(format!(
                "--rigs {}: expected 1..={MAX_RIG_BLOCKS}",
                nodes.len()
            )));
        }
        let filters = nodes.iter().map(N::control_filters).collect();
        Ok(Rigs {
            nodes,
            filters,
            scratch: NodeOutput::default(),
        })
    }

    /// Build rig block `k`'s node from [`rig_config`]`(base, k)` for `k` in `0..n`.
    ///
    /// # Errors
    /// As [`rig_config`], `build` and [`Rigs::new`].
    pub fn build(
        base: &Config,
        n: usize,
        build: impl Fn(&Config) -> Result<N, ConfigError>,
    ) -> Result<Rigs<N>, ConfigError> {
        if n == 0 || n > usize::from(MAX_RIG_BLOCKS) {
            return Err(ConfigError(format!(
                "--rigs {n}: expected 1..={MAX_RIG_BLOCKS}"
            )));
        }
        let nodes = (0..n)
            .map(|k| build(&rig_config(base, k)?))
            .collect::<Result<Vec<_>, _>>()?;
        Rigs::new(nodes)
    }

    /// The nodes, in block order.
    pub fn nodes(&self) -> &[N] {
        &self.nodes
    }

    /// Run `f` on rig `k`'s node and append what it produced to `out`, its plant states
    /// tagged with block `k`.
    fn call(&mut self, k: usize, out: &mut NodeOutput, f: impl FnOnce(&mut N, &mut NodeOutput)) {
        self.scratch.clear();
        f(&mut self.nodes[k], &mut self.scratch);
        out.control.append(&mut self.scratch.control);
        out.events.append(&mut self.scratch.events);
        // `k` < MAX_RIG_BLOCKS (checked in `new`).
        let block = k as u8;
        out.plant_link.extend(
            self.scratch
                .plant_link
                .drain(..)
                .map(|(at, state, _)| (at, state, block)),
        );
    }
}

impl<N: Node> Node for Rigs<N> {
    type Report = RigsReport<N::Report>;
    const NAME: &'static str = N::NAME;

    fn control_filters(&self) -> Vec<Filter> {
        let mut all: Vec<Filter> = Vec::new();
        for filter in self.filters.iter().flatten() {
            if !all.contains(filter) {
                all.push(*filter);
            }
        }
        all
    }

    fn plant_link_filters(&self) -> Vec<Filter> {
        // A node that listens to the plant link listens to its own rig's states.
        (0..self.nodes.len())
            .filter(|&k| !self.nodes[k].plant_link_filters().is_empty())
            .filter_map(|k| plant_state_id(k as u8))
            .map(|id| Filter::standard(id.raw()))
            .collect()
    }

    fn boot(&mut self, now: Duration, out: &mut NodeOutput) {
        for k in 0..self.nodes.len() {
            self.call(k, out, |node, out| node.boot(now, out));
        }
    }

    fn handle(&mut self, now: Duration, frame: &Frame, out: &mut NodeOutput) {
        for k in 0..self.nodes.len() {
            // What rig k's node would get behind its own receive filters.
            if self.filters[k].iter().any(|f| f.matches(frame)) {
                self.call(k, out, |node, out| node.handle(now, frame, out));
            }
        }
    }

    fn handle_plant_link(&mut self, now: Duration, frame: &Frame, out: &mut NodeOutput) {
        let block = match frame.id() {
            Id::Standard(id) => CobId::new(id.as_raw()).and_then(rig_block_of),
            Id::Extended(_) => None,
        };
        let Some(k) = block.map(usize::from).filter(|&k| k < self.nodes.len()) else {
            // Not a state of a rig served here (the receive filters keep these out): rig 0's
            // node gets it unchanged and counts it as not its own.
            self.call(0, out, |node, out| node.handle_plant_link(now, frame, out));
            return;
        };
        // The node reads its rig's states as block 0's.
        let own = StandardId::from(PLANT_STATE_ID);
        let Some(as_block_0) = Frame::fd(own, frame.data()) else {
            return;
        };
        self.call(k, out, |node, out| {
            node.handle_plant_link(now, &as_block_0, out);
        });
    }

    fn poll(&mut self, now: Duration, out: &mut NodeOutput) {
        for k in 0..self.nodes.len() {
            if self.nodes[k].next_deadline().is_some_and(|d| d <= now) {
                self.call(k, out, |node, out| node.poll(now, out));
            }
        }
    }

    fn next_deadline(&self) -> Option<Duration> {
        self.nodes.iter().filter_map(N::next_deadline).min()
    }

    fn shutdown(&mut self, now: Duration, out: &mut NodeOutput) {
        for k in 0..self.nodes.len() {
            self.call(k, out, |node, out| node.shutdown(now, out));
        }
    }

    fn report(&self) -> RigsReport<N::Report> {
        RigsReport(self.nodes.iter().map(N::report).collect())
    }

    fn samples_on(&self, frame: &Frame) -> bool {
        self.nodes.iter().any(|node| node.samples_on(frame))
    }

    fn plant_link_wait(&self) -> Duration {
        self.nodes
            .iter()
            .map(N::plant_link_wait)
            .max()
            .unwrap_or_default()
    }
}
