//! Bit length of CAN frames on the wire.
//!
//! Used for bus-load figures (`controller timing`) and for the transmission time of every frame
//! on the simulated bus. Pure arithmetic: no allocation, no clock, no panics.
//!
//! # Classic CAN — the three counts of can-utils' `canbusload`
//!
//! The counts follow `canframelen.c` of can-utils, which `canbusload` uses:
//!
//! | mode | 11-bit identifier | 29-bit identifier |
//! |---|---|---|
//! | [`Stuffing::None`] (`canbusload -i`) | 47 + 8·n | 67 + 8·n |
//! | [`Stuffing::WorstCase`] (default) | 55 + 10·n | 80 + 10·n |
//! | [`Stuffing::Exact`] (`canbusload -e`) | 47 + 8·n + s | 67 + 8·n + s |
//!
//! with n the number of data bytes and s the number of stuff bits actually inserted.
//!
//! Fields counted, in transmission order:
//!
//! * 11-bit identifier: SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4 (19 bits);
//! * 29-bit identifier: SOF 1, base identifier 11, SRR 1, IDE 1, identifier extension 18, RTR 1,
//!   r1 1, r0 1, DLC 4 (39 bits);
//! * data field 8·n, CRC sequence 15 — SOF to here is the *stuffed region* (34 + 8·n or
//!   54 + 8·n bits);
//! * fixed-form tail: CRC delimiter 1, ACK slot 1, ACK delimiter 1, end of frame 7 (10 bits);
//! * the 3-bit intermission that separates two back-to-back frames.
//!
//! The worst case is the bound of Davis, Burns, Bril and Lukkien (2007) that `canframelen.h`
//! cites: at most one stuff bit every four bits after the first of the stuffed region,
//! `(34 + 8·n − 1) / 4` (resp. `(54 + 8·n − 1) / 4`), rounded as `canframelen.h` rounds it to
//! 55 + 10·n and 80 + 10·n. (can-utils before 2014 used Tindell's looser `(34 + 8·n) / 5`.)
//!
//! The exact count serialises the frame — SOF, arbitration, control and data fields, then the
//! CRC-15 (polynomial 0x4599, initial value 0) computed over them — and inserts a stuff bit of
//! opposite value after every run of five equal bits, stuff bits themselves starting the next run,
//! including one after the last CRC bit when that bit ends a run of five. This is what
//! `cfl_exact()` in `canframelen.c` counts.
//!
//! One deliberate difference: a remote frame has no data field on the wire, so its DLC is
//! transmitted but no data bits are counted. `canbusload` counts the requested length of a remote
//! frame as if it were data (`len · 8`); for the remote frames with a DLC of 0 that CANopen uses
//! (if any) both counts agree.
//!
//! # CAN FD
//!
//! `canbusload` has no exact count for CAN FD, so these follow ISO 11898-1:2015 and the
//! Linux kernel's `can/length.h`:
//!
//! * 11-bit identifier: SOF 1, identifier 11, RRS 1, IDE 1, FDF 1, res 1, BRS 1, ESI 1, DLC 4
//!   (22 bits); 29-bit identifier: SOF 1, base 11, SRR 1, IDE 1, extension 18, RRS 1, FDF 1,
//!   res 1, BRS 1, ESI 1, DLC 4 (41 bits);
//! * data field 8·n (n padded up to a valid FD length: 0..=8, 12, 16, 20, 24, 32, 48, 64);
//! * CRC field: stuff count 4, CRC-17 (n ≤ 16) or CRC-21 (n > 16), and the fixed stuff bits
//!   (6 for CRC-17, 7 for CRC-21) — these are always on the wire, so every mode counts them;
//! * CRC delimiter 1, ACK slot 1, ACK delimiter 1, EOF 7, intermission 3.
//!
//! Dynamic stuffing covers SOF to the end of the data field only. [`Stuffing::WorstCase`] applies
//! the kernel's bound `L + (L − 1) / 4` to that region; [`Stuffing::Exact`] stuffs the actual
//! bits. A run of five that ends exactly at the end of the data field is broken by the first
//! fixed stuff bit (it is the complement of the bit before it), so no extra dynamic stuff bit is
//! counted there.
//!
//! With bit-rate switching the data phase runs from the bit after BRS to the CRC delimiter: ESI,
//! DLC, data, the CRC field and the CRC delimiter are counted at the data bit rate (the two
//! half-bits at the switching points are attributed as whole bits: BRS nominal, CRC delimiter
//! data); everything else is at the nominal bit rate. See [`FdBits`].

use core::time::Duration;
use embedded_can::Id;

/// How stuff bits are counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum Stuffing {
    /// No stuff bits (`canbusload -i`).
    None,
    /// The worst-case number of stuff bits (`canbusload` default).
    WorstCase,
    /// The stuff bits the frame's actual content produces (`canbusload -e`).
    Exact,
}

impl Stuffing {
    /// All three modes, in the order of the `canbusload` options.
    pub const ALL: [Stuffing; 3] = [Stuffing::None, Stuffing::WorstCase, Stuffing::Exact];

    /// Short name for reports: `none`, `worst-case`, `exact`.
    pub const fn name(self) -> &'static str {
        match self {
            Stuffing::None => "none",
            Stuffing::WorstCase => "worst-case",
            Stuffing::Exact => "exact",
        }
    }
}

impl core::fmt::Display for Stuffing {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Bits of the 3-bit intermission that every count here includes.
pub const INTERMISSION_BITS: u32 = 3;

/// Bits of the fixed-form tail of a classic frame: CRC delimiter, ACK slot, ACK delimiter, EOF.
const CLASSIC_TAIL_BITS: u32 = 1 + 1 + 1 + 7;

/// Bits after the CRC delimiter of an FD frame: ACK slot, ACK delimiter, EOF.
const FD_TAIL_BITS: u32 = 1 + 1 + 7;

/// Largest classic payload.
const CLASSIC_MAX_LEN: usize = 8;

/// Largest CAN FD payload.
pub const FD_MAX_LEN: usize = 64;

/// Bit length of a classic data frame carrying `data`, including the intermission.
///
/// Classic frames carry at most 8 bytes; bytes beyond the eighth are ignored.
pub fn data_frame_bits(id: Id, data: &[u8], mode: Stuffing) -> u32 {
    let data = &data[..data.len().min(CLASSIC_MAX_LEN)];
    // `data.len() <= 8`, so the cast is lossless.
    classic_bits(id, false, data.len() as u8, data, mode)
}

/// Bit length of a classic remote frame with data length code `dlc`, including the intermission.
///
/// Only the low four bits of `dlc` exist on the wire. A remote frame has no data field.
pub fn remote_frame_bits(id: Id, dlc: u8, mode: Stuffing) -> u32 {
    classic_bits(id, true, dlc & 0x0F, &[], mode)
}

/// Bit length of any classic frame, including the intermission.
///
/// Dispatches on [`embedded_can::Frame::is_remote_frame`] to [`remote_frame_bits`] or
/// [`data_frame_bits`].
pub fn frame_bits<F: embedded_can::Frame>(frame: &F, mode: Stuffing) -> u32 {
    if frame.is_remote_frame() {
        // Only the low four bits exist on the wire; the mask makes the cast lossless.
        remote_frame_bits(frame.id(), (frame.dlc() & 0x0F) as u8, mode)
    } else {
        data_frame_bits(frame.id(), frame.data(), mode)
    }
}

fn classic_bits(id: Id, remote: bool, dlc_field: u8, data: &[u8], mode: Stuffing) -> u32 {
    let extended = matches!(id, Id::Extended(_));
    let header = if extended { 39 } else { 19 };
    let stuffed_region = header + 8 * data.len() as u32 + 15;
    let unstuffed = stuffed_region + CLASSIC_TAIL_BITS + INTERMISSION_BITS;
    match mode {
        Stuffing::None => unstuffed,
        // canframelen.h: (34 + 8n − 1)/4 + 34 + 8n + 13 rounded to 55 + 10n (80 + 10n for
        // 29-bit identifiers).
        Stuffing::WorstCase => (if extended { 80 } else { 55 }) + 10 * data.len() as u32,
        Stuffing::Exact => unstuffed + classic_stuff_bits(id, remote, dlc_field, data),
    }
}

/// Stuffing automaton: a state is the last bit on the wire and the length of its run
/// (`last · 5 + run`, run 0..=4; the idle bus is state 5: recessive, no run yet).
const IDLE: u8 = 5;

/// `STUFF[k − 1][state][value]` = stuff bits inserted while sending the `k` low bits of `value`
/// (most significant first) from `state`, in the high nibble, and the state after them in the
/// low nibble. Built at compile time from the definition: after five equal bits one of the
/// opposite value is inserted, and it starts the next run.
static STUFF: [[[u8; 256]; 10]; 8] = {
    let mut table = [[[0u8; 256]; 10]; 8];
    let mut k = 1;
    while k <= 8 {
        let mut state = 0;
        while state < 10 {
            let mut value = 0;
            while value < (1 << k) {
                let mut last = state / 5;
                let mut run = state % 5;
                let mut stuffed = 0;
                let mut bit = k;
                while bit > 0 {
                    bit -= 1;
                    let b = (value >> bit) & 1;
                    if b == last {
                        run += 1;
                    } else {
                        last = b;
                        run = 1;
                    }
                    if run == 5 {
                        stuffed += 1;
                        last ^= 1;
                        run = 1;
                    }
                }
                table[k - 1][state][value] = (stuffed << 4 | (last * 5 + run)) as u8;
                value += 1;
            }
            state += 1;
        }
        k += 1;
    }
    table
};

/// `CRC15[k − 1][i]`: the CRC-15 (polynomial 0x4599) register after shifting the `k`-bit value
/// `i` into a register holding `i` in its top `k` bits — the table of the `k`-bits-at-a-time
/// update `crc' = (crc << k) ^ CRC15[k − 1][(crc >> (15 − k)) ^ value]`. For `k` = 8 it is the
/// table `canframelen.c` carries.
static CRC15: [[u16; 256]; 8] = {
    let mut table = [[0u16; 256]; 8];
    let mut k = 1;
    while k <= 8 {
        let mut i = 0;
        while i < (1 << k) {
            let mut crc = (i as u16) << (15 - k);
            let mut step = 0;
            while step < k {
                crc = if crc & 0x4000 != 0 {
                    ((crc << 1) ^ 0x4599) & 0x7FFF
                } else {
                    (crc << 1) & 0x7FFF
                };
                step += 1;
            }
            table[k - 1][i] = crc;
            i += 1;
        }
        k += 1;
    }
    table
};

/// CRC-15 and stuff bits of a bit stream, fed in chunks of up to eight bits.
struct Serial {
    crc: u16,
    state: u8,
    stuffed: u32,
}

impl Serial {
    #[inline(always)]
    fn push(&mut self, value: u32, k: u32) {
        let k_index = (k - 1) as usize;
        let mask = (1u32 << k) - 1;
        let index = ((u32::from(self.crc) >> (15 - k)) ^ value) & mask;
        self.crc = ((self.crc << k) & 0x7FFF) ^ CRC15[k_index][index as usize];
        self.stuff(value, k);
    }

    /// Stuffing only (the CRC field itself is not part of the CRC).
    #[inline(always)]
    fn stuff(&mut self, value: u32, k: u32) {
        let value = value & ((1u32 << k) - 1);
        let entry = STUFF[(k - 1) as usize][usize::from(self.state)][value as usize];
        self.stuffed += u32::from(entry >> 4);
        self.state = entry & 0x0F;
    }
}

/// The serialiser state after SOF, arbitration and control field of a classic frame: constant
/// per identifier, frame type and data length code, so a caller that counts many frames of one
/// identifier may keep it ([`ClassicHeader::exact_bits`] then only serialises the data and CRC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassicHeader {
    crc: u16,
    state: u8,
    stuffed: u8,
    bits: u8,
    /// Data bytes on the wire: the DLC (at most 8) of a data frame, none for a remote frame.
    len: u8,
}

impl ClassicHeader {
    /// The header of a data frame with `len` (at most 8) data bytes.
    pub fn data(id: Id, len: usize) -> Self {
        let (raw, extended) = raw_id(id);
        // `min(8)` makes the cast lossless.
        ClassicHeader::raw(raw, extended, false, len.min(CLASSIC_MAX_LEN) as u8)
    }

    /// The header of a remote frame with data length code `dlc` (its low four bits).
    pub fn remote(id: Id, dlc: u8) -> Self {
        let (raw, extended) = raw_id(id);
        ClassicHeader::raw(raw, extended, true, dlc & 0x0F)
    }

    /// The header from a raw identifier (11 or 29 low bits used), the RTR bit and the DLC field
    /// (four low bits used; a data frame carries `min(dlc, 8)` bytes).
    pub fn raw(id: u32, extended: bool, remote: bool, dlc: u8) -> Self {
        let dlc = dlc & 0x0F;
        let rtr = u32::from(remote);
        let mut s = Serial {
            crc: 0,
            state: IDLE,
            stuffed: 0,
        };
        let bits = if extended {
            // SOF, base 11, SRR, IDE, extension 18, RTR, r1, r0, DLC: 39 bits.
            let header = u64::from((id >> 18) & 0x7FF) << 27
                | 0b11 << 25
                | u64::from(id & 0x3_FFFF) << 7
                | u64::from(rtr) << 6
                | u64::from(dlc);
            s.push((header >> 31) as u32, 8);
            s.push((header >> 23) as u32, 8);
            s.push((header >> 15) as u32, 8);
            s.push((header >> 7) as u32, 8);
            s.push(header as u32, 7);
            39
        } else {
            // SOF, identifier 11, RTR, IDE, r0, DLC: 19 bits.
            let header = (id & 0x7FF) << 7 | rtr << 6 | u32::from(dlc);
            s.push(header >> 11, 8);
            s.push(header >> 3, 8);
            s.push(header, 3);
            19
        };
        ClassicHeader {
            crc: s.crc,
            state: s.state,
            // At most 39 / 4 stuff bits.
            stuffed: s.stuffed as u8,
            bits,
            len: if remote { 0 } else { dlc.min(8) },
        }
    }

    /// The data bytes the frame carries.
    pub fn len(&self) -> u8 {
        self.len
    }

    /// Whether the frame carries no data.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Exact bit length of the frame made of this header and `data`, including the
    /// intermission. `data` gives the header's [`ClassicHeader::len`] bytes (missing ones count
    /// as zero, extra ones are ignored).
    #[inline]
    pub fn exact_bits(&self, data: &[u8]) -> u32 {
        self.stuffed_region(data) + CLASSIC_TAIL_BITS + INTERMISSION_BITS
    }

    /// The stuff bits of the frame with `data`.
    #[inline]
    pub fn stuff_bits(&self, data: &[u8]) -> u32 {
        self.stuffed_region(data) - (u32::from(self.bits) + 8 * u32::from(self.len) + 15)
    }

    /// Bits of SOF .. CRC, stuff bits included.
    #[inline]
    fn stuffed_region(&self, data: &[u8]) -> u32 {
        let mut s = Serial {
            crc: self.crc,
            state: self.state,
            stuffed: u32::from(self.stuffed),
        };
        for i in 0..usize::from(self.len) {
            s.push(u32::from(data.get(i).copied().unwrap_or(0)), 8);
        }
        let crc = u32::from(s.crc);
        s.stuff(crc >> 7, 8);
        s.stuff(crc, 7);
        u32::from(self.bits) + 8 * u32::from(self.len) + 15 + s.stuffed
    }
}

/// An identifier's raw value and format.
fn raw_id(id: Id) -> (u32, bool) {
    match id {
        Id::Standard(id) => (u32::from(id.as_raw()), false),
        Id::Extended(id) => (id.as_raw(), true),
    }
}

/// The stuff bits of a classic frame (`data` of a data frame; none for a remote one).
fn classic_stuff_bits(id: Id, remote: bool, dlc: u8, data: &[u8]) -> u32 {
    let (raw, extended) = raw_id(id);
    ClassicHeader::raw(raw, extended, remote, dlc).stuff_bits(data)
}

/// Bits of a CAN FD frame at each of its two bit rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FdBits {
    /// Bits sent at the nominal (arbitration) bit rate, including the intermission.
    pub nominal: u32,
    /// Bits sent at the data bit rate; 0 when the frame does not switch bit rate.
    pub data: u32,
}

impl FdBits {
    /// All bits of the frame, whatever their rate.
    pub const fn total(self) -> u32 {
        self.nominal + self.data
    }

    /// Time the frame occupies the bus at the given bit rates in bit/s.
    ///
    /// A rate of 0 contributes no time (an ideal link).
    pub fn duration(self, nominal_bitrate: u32, data_bitrate: u32) -> Duration {
        bit_time(self.nominal, nominal_bitrate) + bit_time(self.data, data_bitrate)
    }
}

/// Time `bits` take at `bitrate` bit/s, rounded up to the nanosecond; zero for a bit rate of 0.
pub fn bit_time(bits: u32, bitrate: u32) -> Duration {
    if bitrate == 0 {
        return Duration::ZERO;
    }
    let nanos = (u64::from(bits) * 1_000_000_000).div_ceil(u64::from(bitrate));
    Duration::from_nanos(nanos)
}

/// The smallest valid CAN FD data length that holds `len` bytes (capped at 64).
pub const fn fd_padded_len(len: usize) -> usize {
    match len {
        0..=8 => len,
        9..=12 => 12,
        13..=16 => 16,
        17..=20 => 20,
        21..=24 => 24,
        25..=32 => 32,
        33..=48 => 48,
        _ => 64,
    }
}

/// The data length code of a CAN FD payload of `len` bytes (padded up, capped at 64).
pub const fn fd_dlc(len: usize) -> u8 {
    match fd_padded_len(len) {
        // `0..=8` fits a u8.
        n @ 0..=8 => n as u8,
        12 => 9,
        16 => 10,
        20 => 11,
        24 => 12,
        32 => 13,
        48 => 14,
        _ => 15,
    }
}

/// The payload length of a CAN FD data length code (only the low four bits count).
pub const fn fd_dlc_to_len(dlc: u8) -> usize {
    match dlc & 0x0F {
        n @ 0..=8 => n as usize,
        9 => 12,
        10 => 16,
        11 => 20,
        12 => 24,
        13 => 32,
        14 => 48,
        _ => 64,
    }
}

/// Bit lengths of a CAN FD data frame carrying `data`, split by bit rate.
///
/// `data` is padded with zero bytes to the next valid FD length (as SocketCAN pads it); bytes
/// beyond 64 are ignored. `brs` is the bit-rate-switch flag: without it every bit is counted at
/// the nominal rate. The intermission is included (nominal rate).
pub fn fd_frame_bits(id: Id, brs: bool, data: &[u8], mode: Stuffing) -> FdBits {
    let data = &data[..data.len().min(FD_MAX_LEN)];
    let len = fd_padded_len(data.len());
    let extended = matches!(id, Id::Extended(_));
    // SOF up to and including BRS.
    let arbitration = if extended { 36 } else { 17 };
    // ESI, DLC, data.
    let control_and_data = 1 + 4 + 8 * len as u32;
    // Stuff count, CRC, fixed stuff bits, CRC delimiter.
    let crc_field = if len <= 16 {
        4 + 17 + 6 + 1
    } else {
        4 + 21 + 7 + 1
    };
    let tail = FD_TAIL_BITS + INTERMISSION_BITS;

    let (stuff_nominal, stuff_data) = match mode {
        Stuffing::None => (0, 0),
        Stuffing::WorstCase => {
            let region = arbitration + control_and_data;
            let total = (region - 1) / 4;
            let nominal = (arbitration - 1) / 4;
            (nominal, total - nominal)
        }
        Stuffing::Exact => {
            let mut wire = Wire::new();
            push_arbitration_and_control(&mut wire, id, false, true, fd_dlc(len));
            // `push_arbitration_and_control` stops after BRS for FD frames.
            let nominal = wire.stuff_bits;
            wire.push_bits(0, 1); // ESI: error active.
            wire.push_bits(u32::from(fd_dlc(len)), 4);
            for index in 0..len {
                let byte = data.get(index).copied().unwrap_or(0);
                wire.push_bits(u32::from(byte), 8);
            }
            // A run of five ending the data field is broken by the first fixed stuff bit.
            let data_phase = wire.stuff_bits - nominal - u32::from(wire.run_complete_at_end);
            (nominal, data_phase)
        }
    };

    let nominal_phase = arbitration + stuff_nominal;
    let data_phase = control_and_data + stuff_data + crc_field;
    if brs {
        FdBits {
            nominal: nominal_phase + tail,
            data: data_phase,
        }
    } else {
        FdBits {
            nominal: nominal_phase + data_phase + tail,
            data: 0,
        }
    }
}

/// Pushes SOF, the arbitration field and the control field.
///
/// Classic: up to and including the DLC. FD: up to and including BRS (the caller continues with
/// ESI and the DLC, which belong to the data phase).
fn push_arbitration_and_control(wire: &mut Wire, id: Id, remote: bool, fd: bool, dlc: u8) {
    let rtr = u32::from(remote && !fd);
    wire.push_bits(0, 1); // SOF, dominant.
    match id {
        Id::Standard(id) => {
            wire.push_bits(u32::from(id.as_raw()), 11);
            wire.push_bits(rtr, 1); // RTR (classic) or RRS (FD, always dominant).
            wire.push_bits(0, 1); // IDE: standard.
            if fd {
                wire.push_bits(1, 1); // FDF.
                wire.push_bits(0, 1); // res.
                wire.push_bits(1, 1); // BRS — its value does not change the length.
            } else {
                wire.push_bits(0, 1); // r0.
                wire.push_bits(u32::from(dlc), 4);
            }
        }
        Id::Extended(id) => {
            let raw = id.as_raw();
            wire.push_bits(raw >> 18, 11); // base identifier.
            wire.push_bits(1, 1); // SRR, recessive.
            wire.push_bits(1, 1); // IDE: extended.
            wire.push_bits(raw & 0x3_FFFF, 18); // identifier extension.
            wire.push_bits(rtr, 1); // RTR or RRS.
            if fd {
                wire.push_bits(1, 1); // FDF.
                wire.push_bits(0, 1); // res.
                wire.push_bits(1, 1); // BRS.
            } else {
                wire.push_bits(0, 1); // r1.
                wire.push_bits(0, 1); // r0.
                wire.push_bits(u32::from(dlc), 4);
            }
        }
    }
}

/// A bit serialiser that keeps the CRC-15 of what it was given and counts stuff bits.
struct Wire {
    crc15: u16,
    last: bool,
    run: u32,
    stuff_bits: u32,
    /// Whether the last bit pushed completed a run of five (and so was followed by a stuff bit).
    run_complete_at_end: bool,
}

impl Wire {
    const fn new() -> Self {
        Wire {
            crc15: 0,
            // The bus idles recessive, so SOF (dominant) always starts a new run.
            last: true,
            run: 0,
            stuff_bits: 0,
            run_complete_at_end: false,
        }
    }

    /// Pushes the `count` low bits of `value`, most significant first.
    fn push_bits(&mut self, value: u32, count: u32) {
        for shift in (0..count).rev() {
            self.push((value >> shift) & 1 == 1);
        }
    }

    fn push(&mut self, bit: bool) {
        let feedback = bit ^ (self.crc15 & 0x4000 != 0);
        self.crc15 = (self.crc15 << 1) & 0x7FFF;
        if feedback {
            self.crc15 ^= 0x4599;
        }

        if bit == self.last {
            self.run += 1;
        } else {
            self.last = bit;
            self.run = 1;
        }
        self.run_complete_at_end = self.run == 5;
        if self.run == 5 {
            // The stuff bit has the opposite value and starts the next run.
            self.stuff_bits += 1;
            self.last = !bit;
            self.run = 1;
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use embedded_can::{ExtendedId, StandardId};

    fn sid(raw: u16) -> Id {
        Id::Standard(StandardId::new(raw).unwrap())
    }

    fn eid(raw: u32) -> Id {
        Id::Extended(ExtendedId::new(raw).unwrap())
    }

    fn crc15_of(bytes: &[u8]) -> u16 {
        let mut wire = Wire::new();
        for &byte in bytes {
            wire.push_bits(u32::from(byte), 8);
        }
        wire.crc15
    }

    #[test]
    fn crc15_check_value() {
        // CRC-15/CAN catalogue check value: CRC of the ASCII bytes "123456789".
        assert_eq!(crc15_of(b"123456789"), 0x059E);
    }

    #[test]
    fn no_stuffing_matches_canbusload_constants() {
        // canframelen.c CFL_NO_BITSTUFFING: (eff ? 67 : 47) + len * 8.
        assert_eq!(data_frame_bits(sid(0x123), &[], Stuffing::None), 47);
        assert_eq!(
            data_frame_bits(sid(0x123), &[0; 8], Stuffing::None),
            47 + 64
        );
        assert_eq!(data_frame_bits(eid(0x123), &[], Stuffing::None), 67);
        assert_eq!(
            data_frame_bits(eid(0x1234_5678), &[0; 8], Stuffing::None),
            131
        );
        for len in 0..=8 {
            let data = [0xA5u8; 8];
            let bits = data_frame_bits(sid(0x080), &data[..len], Stuffing::None);
            assert_eq!(bits, 47 + 8 * len as u32);
        }
    }

    #[test]
    fn worst_case_matches_canbusload_constants() {
        // canframelen.h: (34 + 8n − 1)/4 + 34 + 8n + 13 ⇒ 55 + 10n, worked by hand:
        // n = 0: 33/4 = 8,  8 + 34 + 13 = 55;  n = 8: 97/4 = 24, 24 + 98 + 13 = 135.
        // 29 bit, n = 8: (54 + 64 − 1)/4 = 29, 29 + 118 + 13 = 160 = 80 + 80.
        assert_eq!(data_frame_bits(sid(0x7FF), &[], Stuffing::WorstCase), 55);
        assert_eq!(
            data_frame_bits(sid(0x000), &[0; 8], Stuffing::WorstCase),
            135
        );
        assert_eq!(data_frame_bits(eid(0x0), &[], Stuffing::WorstCase), 80);
        assert_eq!(
            data_frame_bits(eid(0x1FFF_FFFF), &[0; 8], Stuffing::WorstCase),
            160
        );
        // And the formula agrees with the rounded expression for every length.
        for n in 0..=8u32 {
            let data = [0u8; 8];
            let exact_bound = (34 + 8 * n - 1) / 4 + 34 + 8 * n + 13;
            assert_eq!(
                data_frame_bits(sid(1), &data[..n as usize], Stuffing::WorstCase),
                exact_bound
            );
        }
    }

    #[test]
    fn exact_zero_length_frame_with_zero_id_by_hand() {
        // ID 0x000, DLC 0: SOF, 11 identifier bits, RTR, IDE, r0 and DLC are 19 dominant bits, and
        // the CRC of nineteen zero bits with initial value 0 is 0, so the stuffed region is 34 zero
        // bits. A stuff bit follows every fifth zero (the stuff bit starts a run of ones that the
        // next zero ends): after zeros 5, 10, 15, 20, 25, 30 — six stuff bits. 47 + 6 = 53.
        assert_eq!(data_frame_bits(sid(0), &[], Stuffing::Exact), 53);
    }

    #[test]
    fn exact_all_ones_identifier_by_hand() {
        // ID 0x7FF, data frame, DLC 0: SOF 0, eleven ones, RTR 0, IDE 0, r0 0, DLC 0000.
        // Ones 1..5 → stuff bit (0), which ends at one 6; ones 6..10 → stuff bit (0); one 11 is a
        // run of one. The seven zeros RTR..DLC → stuff bit (1) after the fifth, two zeros left.
        // The CRC is 0x272F = 010 0111 0010 1111: runs 0 (extends the two zeros to 3), 1, 00,
        // 111, 00, 1, 0, 1111 — none reaches five. Three stuff bits: 47 + 3 = 50.
        assert_eq!(classic_crc(sid(0x7FF), &[]), 0x272F);
        assert_eq!(data_frame_bits(sid(0x7FF), &[], Stuffing::Exact), 50);
    }

    /// Frames run through a line-by-line transcription of `cfl_exact()` from can-utils'
    /// canframelen.c (its byte bitmap, table CRC and count-leading-zeros stuffing loop — an
    /// algorithm independent of the bit serialiser here), with the CRC-15 it computes:
    /// (identifier, extended, data, CRC, stuff bits, exact total). The first two rows are also
    /// worked by hand in the tests above and below.
    type Worked = (u32, bool, &'static [u8], u16, u32, u32);
    const CANBUSLOAD_EXACT: &[Worked] = &[
        (0x000, false, &[], 0x0000, 6, 53),
        (0x000, false, &[0; 8], 5211, 16, 127),
        (0x7FF, false, &[0xFF; 8], 19593, 15, 126),
        (0x080, false, &[0x01], 1537, 4, 59),
        (0x123, false, &[0xDE, 0xAD, 0xBE, 0xEF], 20075, 2, 81),
        (
            0x201,
            false,
            &[0x0F, 0x00, 0xE8, 0x03, 0x00, 0x00],
            21625,
            8,
            103,
        ),
        (0x701, false, &[0x05], 19726, 3, 58),
        (0x0000_0000, true, &[], 17936, 7, 74),
        (0x1FFF_FFFF, true, &[0xFF; 8], 7017, 18, 149),
        (
            0x1234_5678,
            true,
            &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88],
            1218,
            3,
            134,
        ),
    ];

    fn classic_crc(id: Id, data: &[u8]) -> u16 {
        let mut wire = Wire::new();
        push_arbitration_and_control(&mut wire, id, false, false, data.len() as u8);
        for &byte in data {
            wire.push_bits(u32::from(byte), 8);
        }
        wire.crc15
    }

    #[test]
    fn exact_matches_canbusload_worked_examples() {
        for &(raw, extended, data, crc, stuff, total) in CANBUSLOAD_EXACT {
            let id = if extended { eid(raw) } else { sid(raw as u16) };
            assert_eq!(classic_crc(id, data), crc, "CRC of {raw:#x} {data:02x?}");
            let none = data_frame_bits(id, data, Stuffing::None);
            let exact = data_frame_bits(id, data, Stuffing::Exact);
            assert_eq!(exact, total, "exact bits of {raw:#x} {data:02x?}");
            assert_eq!(exact - none, stuff, "stuff bits of {raw:#x} {data:02x?}");
        }
    }

    fn reference_stuff_bits(id: Id, remote: bool, dlc: u8, data: &[u8]) -> u32 {
        let mut wire = Wire::new();
        push_arbitration_and_control(&mut wire, id, remote, false, dlc);
        for &byte in data {
            wire.push_bits(u32::from(byte), 8);
        }
        let crc = wire.crc15;
        wire.push_bits(u32::from(crc), 15);
        wire.stuff_bits
    }

    #[test]
    fn table_stuffing_matches_bit_by_bit_for_every_standard_identifier() {
        let patterns: [&[u8]; 5] = [&[], &[0x00], &[0xFF, 0x00, 0xFF], &[0x83; 5], &[0x1F; 8]];
        for raw in 0..=0x7FF {
            for data in patterns {
                let id = sid(raw);
                assert_eq!(
                    classic_stuff_bits(id, false, data.len() as u8, data),
                    reference_stuff_bits(id, false, data.len() as u8, data),
                    "{raw:#x} {data:02x?}"
                );
            }
            assert_eq!(
                classic_stuff_bits(sid(raw), true, 3, &[]),
                reference_stuff_bits(sid(raw), true, 3, &[])
            );
        }
    }

    #[test]
    fn crc_table_matches_canframelen() {
        // First entries of the table in canframelen.c.
        assert_eq!(&CRC15[7][..4], &[0x0000, 0x4599, 0x4EAB, 0x0B32]);
        assert_eq!(CRC15[7][255], 0x0095);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(20_000))]
        #[test]
        fn run_counting_matches_bit_by_bit_stuffing(
            raw in 0u32..0x2000_0000,
            extended: bool,
            remote: bool,
            data in proptest::collection::vec(proptest::num::u8::ANY, 0..=8),
            runs: bool,
        ) {
            // Half the cases with long runs of equal bits, where stuffing happens.
            let data: Vec<u8> = if runs { data.iter().map(|b| b & 0x81).collect() } else { data };
            let id = if extended { eid(raw) } else { sid((raw & 0x7FF) as u16) };
            let (dlc, data) = if remote { ((raw % 16) as u8, &[][..]) } else { (data.len() as u8, &data[..]) };
            proptest::prop_assert_eq!(
                classic_stuff_bits(id, remote, dlc, data),
                reference_stuff_bits(id, remote, dlc, data)
            );
        }
    }

    #[test]
    fn exact_never_exceeds_worst_case() {
        let patterns: [[u8; 8]; 4] = [
            [0; 8],
            [0xFF; 8],
            [0x0F; 8],
            [0xF0, 0x78, 0x3C, 0x1E, 0x0F, 0x87, 0xC3, 0xE1],
        ];
        for raw in (0..0x800u16).step_by(7) {
            for pattern in &patterns {
                for len in 0..=8 {
                    let id = sid(raw);
                    let exact = data_frame_bits(id, &pattern[..len], Stuffing::Exact);
                    assert!(exact >= data_frame_bits(id, &pattern[..len], Stuffing::None));
                    assert!(exact <= data_frame_bits(id, &pattern[..len], Stuffing::WorstCase));
                }
            }
        }
    }

    #[test]
    fn remote_frames_have_no_data_field() {
        // DLC 0 remote frame of 0x000: SOF..DLC are 18 zeros and a recessive RTR — the same count
        // as a data frame except for the RTR bit.
        assert_eq!(remote_frame_bits(sid(0x701), 0, Stuffing::None), 47);
        assert_eq!(remote_frame_bits(sid(0x701), 8, Stuffing::None), 47);
        assert_eq!(remote_frame_bits(eid(0x701), 8, Stuffing::WorstCase), 80);
        // The recessive RTR breaks the run of zeros of ID 0x000 (SOF + 11 zeros: stuff after
        // zero 5 and 10, zeros 11, 12 then RTR 1). With DLC 0 canbusload's cfl_exact() counts the
        // same frame: CRC 29637, 3 stuff bits, 50 bits.
        assert_eq!(remote_frame_bits(sid(0), 0, Stuffing::Exact), 50);
        assert_eq!(data_frame_bits(sid(0), &[], Stuffing::Exact), 53);
    }

    #[test]
    fn generic_frame_dispatch() {
        struct F {
            id: Id,
            remote: bool,
            dlc: usize,
            data: [u8; 8],
        }
        impl embedded_can::Frame for F {
            fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
                let mut buf = [0; 8];
                buf.get_mut(..data.len())?.copy_from_slice(data);
                Some(F {
                    id: id.into(),
                    remote: false,
                    dlc: data.len(),
                    data: buf,
                })
            }
            fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
                Some(F {
                    id: id.into(),
                    remote: true,
                    dlc,
                    data: [0; 8],
                })
            }
            fn is_extended(&self) -> bool {
                matches!(self.id, Id::Extended(_))
            }
            fn is_remote_frame(&self) -> bool {
                self.remote
            }
            fn id(&self) -> Id {
                self.id
            }
            fn dlc(&self) -> usize {
                self.dlc
            }
            fn data(&self) -> &[u8] {
                if self.remote {
                    &[]
                } else {
                    &self.data[..self.dlc]
                }
            }
        }
        use embedded_can::Frame as _;
        let data = F::new(sid(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        assert_eq!(frame_bits(&data, Stuffing::Exact), 81);
        let remote = F::new_remote(sid(0x123), 4).unwrap();
        assert_eq!(frame_bits(&remote, Stuffing::None), 47);
    }

    #[test]
    fn oversized_classic_payload_is_truncated() {
        let data = [0u8; 12];
        assert_eq!(
            data_frame_bits(sid(0), &data, Stuffing::Exact),
            data_frame_bits(sid(0), &data[..8], Stuffing::Exact)
        );
    }

    #[test]
    fn fd_no_stuffing_matches_kernel_lengths() {
        // can/length.h without dynamic stuffing, with intermission:
        // 11 bit: 22 + 8n + 28 (CRC17 field incl. delimiter) + 9 + 3 = 62 + 8n for n ≤ 16.
        assert_eq!(
            fd_frame_bits(sid(0x100), false, &[], Stuffing::None).total(),
            62
        );
        assert_eq!(
            fd_frame_bits(sid(0x100), false, &[0; 16], Stuffing::None).total(),
            62 + 128
        );
        // n = 64: 22 + 512 + 33 + 9 + 3 = 579; 29 bit adds 19.
        assert_eq!(
            fd_frame_bits(sid(0x100), false, &[0; 64], Stuffing::None).total(),
            579
        );
        assert_eq!(
            fd_frame_bits(eid(0x100), false, &[0; 64], Stuffing::None).total(),
            598
        );
        // 20 bytes pad to 20, 17 bytes pad to 20 as well.
        assert_eq!(
            fd_frame_bits(sid(1), false, &[0; 17], Stuffing::None),
            fd_frame_bits(sid(1), false, &[0; 20], Stuffing::None)
        );
    }

    #[test]
    fn fd_worst_case_matches_kernel_bound() {
        // can/length.h: stuffed region L = 22 + 8n, L + (L − 1)/4. n = 64: L = 534, 534 + 133 =
        // 667, + 33 + 9 + 3 = 712.
        assert_eq!(
            fd_frame_bits(sid(0), false, &[0; 64], Stuffing::WorstCase).total(),
            712
        );
        // n = 0: L = 22, 22 + 5 + 28 + 12 = 67.
        assert_eq!(
            fd_frame_bits(sid(0), false, &[], Stuffing::WorstCase).total(),
            67
        );
    }

    #[test]
    fn fd_bit_rate_split() {
        // 11 bit, n = 8, no stuffing. Nominal: SOF..BRS 17 + ACK, ACK delimiter, EOF 9 + IFS 3 =
        // 29. Data: ESI 1 + DLC 4 + 64 + stuff count 4 + CRC17 + 6 fixed stuff + delimiter = 97.
        let bits = fd_frame_bits(sid(0x181), true, &[0; 8], Stuffing::None);
        assert_eq!(
            bits,
            FdBits {
                nominal: 29,
                data: 97
            }
        );
        assert_eq!(bits.total(), 62 + 64);
        // 1 Mbit/s nominal, 5 Mbit/s data: 29 µs + 19.4 µs.
        assert_eq!(
            bits.duration(1_000_000, 5_000_000),
            Duration::from_nanos(29_000 + 19_400)
        );
        let unswitched = fd_frame_bits(sid(0x181), false, &[0; 8], Stuffing::None);
        assert_eq!(
            unswitched,
            FdBits {
                nominal: 126,
                data: 0
            }
        );
    }

    #[test]
    fn fd_exact_by_hand() {
        // ID 0x000, no data: SOF 0, 11 zeros, RRS 0, IDE 0 → 14 zeros: stuff after zeros 5 and 10
        // (2 stuff bits, both in the arbitration phase). Then FDF 1, res 0, BRS 1 — but after the
        // second stuff (1) the zeros 11..14 run for 4, FDF (1) ends it. ESI 0, DLC 0000: after
        // BRS (1) the five zeros ESI+DLC complete a run at the very end of the data phase region;
        // the first fixed stuff bit breaks it, so it is not counted.
        let bits = fd_frame_bits(sid(0), true, &[], Stuffing::Exact);
        assert_eq!(bits.nominal, 17 + 2 + 12);
        assert_eq!(bits.data, 5 + 28);
        // With one byte 0x00 the run of zeros continues into the data: ESI..DLC(0001)? DLC is 1 =
        // 0001: ESI 0 + 000 is four zeros, then 1; then eight zeros: stuff after the 5th,
        // and the last three zeros end the field without completing a run. One data stuff bit.
        let bits = fd_frame_bits(sid(0), true, &[0], Stuffing::Exact);
        assert_eq!(bits.nominal, 31);
        assert_eq!(bits.data, 5 + 8 + 1 + 28);
    }

    #[test]
    fn fd_exact_between_none_and_worst_case() {
        for len in [0usize, 1, 8, 12, 16, 20, 32, 64] {
            for fill in [0x00u8, 0xFF, 0x55, 0x0F, 0x1F] {
                let data = [fill; 64];
                for id in [sid(0), sid(0x7FF), eid(0x1555_5555), eid(0)] {
                    let none = fd_frame_bits(id, true, &data[..len], Stuffing::None);
                    let exact = fd_frame_bits(id, true, &data[..len], Stuffing::Exact);
                    let worst = fd_frame_bits(id, true, &data[..len], Stuffing::WorstCase);
                    assert!(none.total() <= exact.total() && exact.total() <= worst.total());
                    assert!(none.nominal <= exact.nominal && exact.nominal <= worst.nominal);
                }
            }
        }
    }

    #[test]
    fn fd_lengths() {
        assert_eq!(fd_padded_len(9), 12);
        assert_eq!(fd_padded_len(64), 64);
        assert_eq!(fd_padded_len(200), 64);
        for dlc in 0..16u8 {
            assert_eq!(fd_dlc(fd_dlc_to_len(dlc)), dlc);
        }
    }

    #[test]
    fn bit_time_rounds_up_and_handles_zero() {
        assert_eq!(bit_time(111, 1_000_000), Duration::from_micros(111));
        assert_eq!(bit_time(1, 3), Duration::from_nanos(333_333_334));
        assert_eq!(bit_time(1000, 0), Duration::ZERO);
        assert_eq!(
            bit_time(u32::MAX, 1),
            Duration::from_secs(u64::from(u32::MAX))
        );
    }
}
