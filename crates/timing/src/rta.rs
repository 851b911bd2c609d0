//! Worst-case response times of a periodic CAN message set.
//!
//! The revised analysis of Davis, Burns, Bril and Lukkien (2007), "Controller Area Network (CAN)
//! schedulability analysis: refuted, revisited and revised", Real-Time Systems 35(3), section 5
//! (the exact test for non-preemptive fixed-priority scheduling on CAN):
//!
//! * transmission time `C_m = (g + 8·s_m + 13 + ⌊(g + 8·s_m − 1)/4⌋)·τ_bit`, with `g = 34` for
//!   11-bit and `g = 54` for 29-bit identifiers (eq. 1; the 13 include the 3-bit intermission);
//! * blocking `B_m = max C_k` over the lower-priority messages (eq. 4);
//! * the level-m busy period `t_m = B_m + Σ_{k ∈ hep(m)} ⌈(t_m + J_k)/T_k⌉·C_k`, iterated from
//!   `C_m` (eq. 12), which gives the number of instances to check, `Q_m = ⌈(t_m + J_m)/T_m⌉`
//!   (eq. 13);
//! * for each instance q = 0..Q_m the queuing delay
//!   `w_m(q) = B_m + q·C_m + Σ_{k ∈ hp(m)} ⌈(w_m(q) + J_k + τ_bit)/T_k⌉·C_k` (eq. 15) and the
//!   response time `R_m(q) = J_m + w_m(q) − q·T_m + C_m` (eq. 16); `R_m = max_q R_m(q)`.
//!
//! A CAN FD frame with bit-rate switching ([`Message::fd_data_bitrate`]) takes the CAN FD
//! worst case instead of eq. 1: its arbitration bits (SOF to BRS) and its tail (CRC delimiter,
//! ACK, EOF, intermission) at the nominal rate, the rest at the data rate, with the worst-case
//! stuff bits of each phase ([`protocol::bits::fd_frame_bits`]); arbitration, blocking and
//! the fixed points are the same.
//!
//! Two refinements for a system whose frames are known: a message may carry the bits of its
//! longest frame as sent ([`Message::bits`], exact stuffing) instead of the worst case of its
//! length, and a message set released together each cycle, whose other traffic is shown to
//! end before the next release, may be analysed from an idle bus ([`Blocking::Idle`]: no
//! blocking term).
//!
//! Deadlines are implicit (`D_m = T_m`). Arithmetic is in integer picoseconds, so the ceilings
//! are exact. A message set with utilisation ≥ 1 has an unbounded busy period; the analysis then
//! reports no bound for the messages whose busy period does not close.

use serde::Serialize;

/// One periodic message to analyse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Message {
    /// Arbitration priority: lower wins (see [`arbitration_key`]).
    pub priority: u64,
    /// Whether the identifier is a 29-bit one.
    pub extended: bool,
    /// Largest payload in bytes (0 for remote frames).
    pub max_len: u8,
    /// Period `T_m` in ns.
    pub period_ns: u64,
    /// Queuing jitter `J_m` in ns.
    pub jitter_ns: u64,
    /// `Some(rate)`: a CAN FD frame with bit-rate switching, its data phase at `rate` bit/s;
    /// `None`: a classic frame.
    pub fd_data_bitrate: Option<u32>,
    /// `Some`: the bits of the message's longest frame as sent (exact stuffing, at each rate),
    /// its transmission time instead of the worst case of `max_len` bytes; for a bound on
    /// the frames a system really sends rather than on any payload of that length.
    pub bits: Option<protocol::bits::FdBits>,
}

/// What may hold the bus at a message's critical instant (its blocking `B_m`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blocking {
    /// Any lower-priority frame may just have started: `B_m = max C_k` over them (Davis
    /// eq. 4), for messages released at arbitrary instants.
    LowerPriority,
    /// The bus is idle at the critical instant (`B_m = 0`): for a message set released
    /// together each cycle whose other traffic is known to end before the next release.
    Idle,
}

impl Message {
    /// The worst-case transmission time `C_m` in ps, the nominal bit time being `tau` ps.
    fn transmission_ps(&self, tau: u64) -> u64 {
        let data_tau = |rate: Option<u32>| {
            rate.map_or(tau, |r| 1_000_000_000_000u64.div_ceil(u64::from(r.max(1))))
        };
        if let Some(bits) = self.bits {
            return u64::from(bits.nominal) * tau
                + u64::from(bits.data) * data_tau(self.fd_data_bitrate);
        }
        match self.fd_data_bitrate {
            None => worst_case_bits(self.extended, self.max_len) * tau,
            Some(data_bitrate) => {
                let id = if self.extended {
                    embedded_can::Id::Extended(embedded_can::ExtendedId::ZERO)
                } else {
                    embedded_can::Id::Standard(embedded_can::StandardId::ZERO)
                };
                let payload = [0u8; protocol::bits::FD_MAX_LEN];
                let len = usize::from(self.max_len).min(payload.len());
                let bits = protocol::bits::fd_frame_bits(
                    id,
                    true,
                    &payload[..len],
                    protocol::bits::Stuffing::WorstCase,
                );
                u64::from(bits.nominal) * tau + u64::from(bits.data) * data_tau(Some(data_bitrate))
            }
        }
    }
}

/// The bound of one message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bound {
    /// Worst-case transmission time `C_m` in µs.
    pub transmission_us: f64,
    /// Blocking `B_m` in µs.
    pub blocking_us: f64,
    /// Length of the level-m busy period in µs (`None` when it does not close).
    pub busy_period_us: Option<f64>,
    /// Instances checked (`Q_m`).
    pub instances: u64,
    /// Worst-case response time `R_m` in µs (`None` when unbounded).
    pub response_us: Option<f64>,
    /// Whether `R_m ≤ D_m = T_m`.
    pub schedulable: bool,
}

/// Davis et al.'s worst-case number of bits of a classic frame with `len` data bytes.
pub const fn worst_case_bits(extended: bool, len: u8) -> u64 {
    let g = if extended { 54 } else { 34 };
    let s = len as u64;
    g + 8 * s + 13 + (g + 8 * s - 1) / 4
}

/// Arbitration order of a `canid_t`-style key (identifier with `EFF`/`RTR` flags): the base
/// identifier first; at equal base a standard data frame beats a standard remote frame, which
/// beats any extended frame (SRR and IDE are recessive); extended frames then compare by their
/// 18 extension bits and finally data before remote.
pub fn arbitration_key(id: u32, extended: bool, remote: bool) -> u64 {
    let rtr = u64::from(remote);
    if extended {
        let base = u64::from(id >> 18) & 0x7FF;
        let extension = u64::from(id) & 0x3_FFFF;
        base << 21 | 1 << 20 | extension << 1 | rtr
    } else {
        (u64::from(id) & 0x7FF) << 21 | rtr
    }
}

/// The most iterations of any fixed point before the analysis gives up (never reached by a
/// message set whose busy periods close).
const MAX_ITERATIONS: usize = 100_000;

/// Analyses `messages` at `bitrate` bit/s, each blocked by the longest lower-priority frame;
/// bounds come back in the order given.
pub fn analyse(messages: &[Message], bitrate: u32) -> Vec<Bound> {
    analyse_with(messages, bitrate, Blocking::LowerPriority)
}

/// Analyses `messages` at `bitrate` bit/s with `blocking`; bounds come back in the order
/// given.
pub fn analyse_with(messages: &[Message], bitrate: u32, blocking: Blocking) -> Vec<Bound> {
    if bitrate == 0 {
        return messages
            .iter()
            .map(|_| Bound {
                transmission_us: 0.0,
                blocking_us: 0.0,
                busy_period_us: None,
                instances: 0,
                response_us: None,
                schedulable: false,
            })
            .collect();
    }
    // τ_bit in picoseconds, rounded up (exact for the usual bit rates).
    let tau = 1_000_000_000_000u64.div_ceil(u64::from(bitrate));
    let ps = |ns: u64| ns.saturating_mul(1000);
    let c: Vec<u64> = messages.iter().map(|m| m.transmission_ps(tau)).collect();
    let us = |p: u64| p as f64 / 1e6;

    messages
        .iter()
        .enumerate()
        .map(|(m, msg)| {
            let higher: Vec<usize> = (0..messages.len())
                .filter(|&k| k != m && messages[k].priority < msg.priority)
                .collect();
            let blocking = match blocking {
                Blocking::LowerPriority => (0..messages.len())
                    .filter(|&k| k != m && messages[k].priority > msg.priority)
                    .map(|k| c[k])
                    .max()
                    .unwrap_or(0),
                Blocking::Idle => 0,
            };
            let t_m = ps(msg.period_ns).max(1);
            let j_m = ps(msg.jitter_ns);
            let c_m = c[m];
            let interference = |window: u64, extra: u64| -> u64 {
                higher
                    .iter()
                    .map(|&k| {
                        let t_k = ps(messages[k].period_ns).max(1);
                        (window + ps(messages[k].jitter_ns) + extra).div_ceil(t_k) * c[k]
                    })
                    .sum()
            };
            let mut bound = Bound {
                transmission_us: us(c_m),
                blocking_us: us(blocking),
                busy_period_us: None,
                instances: 0,
                response_us: None,
                schedulable: false,
            };

            // Level-m busy period (hep = hp ∪ {m}).
            let limit = t_m.saturating_mul(1000);
            let mut busy = c_m;
            let mut closed = false;
            for _ in 0..MAX_ITERATIONS {
                let next = blocking + interference(busy, 0) + (busy + j_m).div_ceil(t_m) * c_m;
                if next == busy {
                    closed = true;
                    break;
                }
                busy = next;
                if busy > limit {
                    break;
                }
            }
            if !closed {
                return bound;
            }
            bound.busy_period_us = Some(us(busy));
            let instances = (busy + j_m).div_ceil(t_m);
            bound.instances = instances;

            let mut worst = 0u64;
            let mut w = blocking;
            for q in 0..instances {
                w = w.max(blocking + q * c_m);
                let mut converged = false;
                for _ in 0..MAX_ITERATIONS {
                    let next = blocking + q * c_m + interference(w, tau);
                    if next == w {
                        converged = true;
                        break;
                    }
                    w = next;
                    if w > limit {
                        break;
                    }
                }
                if !converged {
                    return bound;
                }
                let response = (j_m + w + c_m).saturating_sub(q * t_m);
                worst = worst.max(response);
            }
            bound.response_us = Some(us(worst));
            bound.schedulable = worst <= t_m;
            bound
        })
        .collect()
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn worst_case_bits_match_davis_eq_1() {
        // g = 34: 34 + 64 + 13 + ⌊97/4⌋ = 111 + 24 = 135 for 8 bytes; 47 + 8 = 55 for none.
        assert_eq!(worst_case_bits(false, 8), 135);
        assert_eq!(worst_case_bits(false, 0), 55);
        // g = 54: 54 + 64 + 13 + ⌊117/4⌋ = 131 + 29 = 160.
        assert_eq!(worst_case_bits(true, 8), 160);
    }

    #[test]
    fn arbitration_order() {
        let std_data = arbitration_key(0x123, false, false);
        let std_remote = arbitration_key(0x123, false, true);
        let ext_same_base = arbitration_key(0x123 << 18, true, false);
        let std_next = arbitration_key(0x124, false, false);
        assert!(std_data < std_remote);
        assert!(std_remote < ext_same_base);
        assert!(ext_same_base < std_next);
        assert!(arbitration_key(0x080, false, false) < arbitration_key(0x181, false, false));
    }

    fn message(priority: u64, len: u8, period_us: u64, jitter_us: u64) -> Message {
        Message {
            priority,
            extended: false,
            max_len: len,
            period_ns: period_us * 1000,
            jitter_ns: jitter_us * 1000,
            fd_data_bitrate: None,
            bits: None,
        }
    }

    /// Frames as sent, from an idle bus: three messages of 100, 120 and 80 bits at 1 Mbit/s
    /// (the 80-bit one with 40 of them at a 4 Mbit/s data phase: 40 + 10 = 50 µs) respond at
    /// 100, 220 and 270 µs; with blocking by lower priorities the first two wait 120 µs more
    /// and 50 µs more.
    #[test]
    fn frames_as_sent_from_an_idle_bus() {
        let sent = |priority, nominal, data, fd: Option<u32>| Message {
            bits: Some(protocol::bits::FdBits { nominal, data }),
            fd_data_bitrate: fd,
            ..message(priority, 8, 10_000, 0)
        };
        let set = [
            sent(1, 100, 0, None),
            sent(2, 120, 0, None),
            sent(3, 40, 40, Some(4_000_000)),
        ];
        let idle = analyse_with(&set, 1_000_000, Blocking::Idle);
        let responses: Vec<_> = idle.iter().map(|b| b.response_us).collect();
        assert_eq!(responses, [Some(100.0), Some(220.0), Some(270.0)]);
        assert_eq!(idle[2].transmission_us, 50.0);
        let blocked = analyse(&set, 1_000_000);
        let responses: Vec<_> = blocked.iter().map(|b| b.response_us).collect();
        assert_eq!(responses, [Some(220.0), Some(270.0), Some(270.0)]);
    }

    /// An 8-byte FD frame with BRS at 1/5 Mbit/s: 17 arbitration bits + ⌊16/4⌋ = 4 stuff bits
    /// and the 12-bit tail (ACK slot, ACK delimiter, EOF, intermission) at 1 µs; ESI, DLC and
    /// 64 data bits (69), the worst-case stuff bits of the whole stuffed region less those of
    /// the arbitration (⌊(17 + 69 − 1)/4⌋ − 4 = 17), stuff count, CRC-17, fixed stuff bits and
    /// the CRC delimiter (4 + 17 + 6 + 1 = 28) at 200 ns: 33 µs + 114 · 0.2 µs = 55.8 µs.
    #[test]
    fn an_fd_frame_with_brs_has_its_phases_at_their_rates() {
        let fd = Message {
            fd_data_bitrate: Some(5_000_000),
            ..message(1, 8, 10_000, 0)
        };
        let bounds = analyse(&[fd, message(2, 8, 10_000, 0)], 1_000_000);
        assert_eq!(bounds[0].transmission_us, 55.8);
        assert_eq!(bounds[1].transmission_us, 135.0);
        assert_eq!(bounds[0].blocking_us, 135.0);
        assert_eq!(bounds[1].response_us, Some(55.8 + 135.0));
    }

    /// Three 8-byte messages at 125 kbit/s (τ = 8 µs, C = 135 τ = 1080 µs), periods 2700,
    /// 3780 and 3780 µs, no jitter: the lowest-priority message's *second* instance has the
    /// longest response — the case the revised analysis was written for (an analysis of the
    /// first instance alone would answer 3240 µs).
    ///
    /// Worked by hand:
    /// * A: B = 1080; busy period 1080 → 2160 (closes), Q = 1; w(0) = 1080; R = 2160.
    /// * B: B = 1080; w(0) = 1080 + ⌈(w + 8)/2700⌉·1080 → 2160; R = 3240.
    /// * C: B = 0; busy period t = ⌈t/2700⌉·1080 + 2·⌈t/3780⌉·1080 from 1080:
    ///   3240 → 4320 → 6480 → 7560 → 7560 (⌈7560/2700⌉ = 3, ⌈7560/3780⌉ = 2); Q = 2.
    ///   q = 0: w = ⌈(w + 8)/2700⌉·1080 + ⌈(w + 8)/3780⌉·1080 from 0 → 2160; R = 3240.
    ///   q = 1: w = 1080 + … from 2160 → 3240 → 4320 → 5400 → 6480 → 6480;
    ///   R = 6480 − 3780 + 1080 = 3780 = D: schedulable, just.
    #[test]
    fn second_instance_is_the_worst() {
        let set = [
            message(1, 8, 2700, 0),
            message(2, 8, 3780, 0),
            message(3, 8, 3780, 0),
        ];
        let bounds = analyse(&set, 125_000);
        assert_eq!(bounds[0].transmission_us, 1080.0);
        assert_eq!(bounds[0].response_us, Some(2160.0));
        assert_eq!(bounds[1].response_us, Some(3240.0));
        let c = bounds[2];
        assert_eq!(c.busy_period_us, Some(7560.0));
        assert_eq!(c.instances, 2);
        assert_eq!(c.response_us, Some(3780.0));
        assert!(c.schedulable);
    }

    /// Utilisation above 1 (1080/2500 + 2·1080/3500 = 1.049): the lowest-priority busy period
    /// never closes, so that message has no bound; the two above it still have theirs.
    /// With the last period at 5000 µs (U = 0.957) the busy period closes:
    /// 1080 → 3240 → 4320 → 5400 → 7560 → 9720 → 9720 (⌈9720/2500⌉ = 4, ⌈9720/3500⌉ = 3,
    /// ⌈9720/5000⌉ = 2: (4 + 3 + 2)·1080), Q = 2; q = 0 gives R = 3240, q = 1 converges at
    /// w = 6480, R = 6480 − 5000 + 1080 = 2560; R_C = 3240.
    #[test]
    fn overload_has_no_bound() {
        let set = [
            message(1, 8, 2500, 0),
            message(2, 8, 3500, 0),
            message(3, 8, 3500, 0),
        ];
        let bounds = analyse(&set, 125_000);
        assert_eq!(bounds[0].response_us, Some(2160.0));
        assert_eq!(bounds[1].response_us, Some(3240.0));
        assert_eq!(bounds[2].response_us, None);
        assert!(!bounds[2].schedulable);

        let set = [
            message(1, 8, 2500, 0),
            message(2, 8, 3500, 0),
            message(3, 8, 5000, 0),
        ];
        let c = analyse(&set, 125_000)[2];
        assert_eq!(c.busy_period_us, Some(9720.0));
        assert_eq!(c.instances, 2);
        assert_eq!(c.response_us, Some(3240.0));
    }

    /// Jitter enters both the interference and the response: one high-priority message
    /// (T = 1000 µs, J = 100 µs) over one low-priority one, at 1 Mbit/s with 0-byte frames
    /// (C = 55 µs each).
    /// * high: B = 55; busy t = 55 + ⌈(t + 100)/1000⌉·55 → 110; Q = ⌈210/1000⌉ = 1;
    ///   w = 55; R = 100 + 55 + 55 = 210 µs.
    /// * low (J = 0): B = 0; busy t = ⌈(t + 100)/1000⌉·55 + ⌈t/1000⌉·55 from 55 → 110 → 110;
    ///   Q = 1; w = ⌈(w + 100 + 1)/1000⌉·55 from 0 → 55 → 55; R = 55 + 55 = 110 µs.
    #[test]
    fn jitter_and_blocking() {
        let set = [message(1, 0, 1000, 100), message(2, 0, 1000, 0)];
        let bounds = analyse(&set, 1_000_000);
        assert_eq!(bounds[0].blocking_us, 55.0);
        assert_eq!(bounds[0].response_us, Some(210.0));
        assert_eq!(bounds[1].blocking_us, 0.0);
        assert_eq!(bounds[1].response_us, Some(110.0));
    }
}
