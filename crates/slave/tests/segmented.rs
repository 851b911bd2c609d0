//! The SDO client machine against the slave's server, with no bus: request payloads go in as
//! frames to the slave, its response frames' payloads go back to the client, in a loop.

use std::time::Duration;

use embedded_can::Frame;
use proptest::prelude::*;
use protocol::frame::{TestFrame, classic};
use protocol::id::NodeId;
use protocol::od::{Access, DataType, ObjectAddr};
use protocol::sdo::client::{ClientTransfer, Step, TransferError};
use protocol::sdo::{AbortCode, ClientCommand, SegmentData, ServerCommand};
use slave::sdo::SERVER_TIMEOUT;
use slave::{
    CommunicationConfig, Dictionary, Entry, Identity, Slave, SlaveOutput, Value,
    insert_communication_objects,
};

const NODE: u8 = 5;
/// A writable domain of up to 300 bytes.
const BLOB: ObjectAddr = ObjectAddr::new(0x2200, 0);
/// A read-only visible string.
const NAME: ObjectAddr = ObjectAddr::new(0x1008, 0);
/// A writable 32-bit scalar.
const GAIN: ObjectAddr = ObjectAddr::new(0x2201, 0);
/// The heartbeat consumer's first entry.
const CONSUMER_1: ObjectAddr = ObjectAddr::new(0x1016, 1);
const DEVICE_NAME: &str = "pendulum-can test node";

fn node() -> NodeId {
    NodeId::new(NODE).unwrap()
}

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn slave() -> Slave<Dictionary> {
    let mut od = Dictionary::new();
    insert_communication_objects(
        &mut od,
        &CommunicationConfig {
            node: node(),
            identity: Identity::default(),
            heartbeat_period_ms: 0,
            consumers: Vec::new(),
            consumer_slots: 2,
        },
    );
    od.insert(
        BLOB,
        Entry::bytes(Access::ReadWrite, DataType::Domain, b"").capacity(300),
    )
    .insert(NAME, Entry::visible_string(Access::Const, DEVICE_NAME))
    .insert(GAIN, Entry::rw(Value::U32(7)));
    let mut slave = Slave::new(node(), od);
    let _: SlaveOutput<TestFrame> = slave.boot(ms(0));
    slave
}

/// Hand one request payload to the slave: its response payload, if it sent one.
fn exchange(slave: &mut Slave<Dictionary>, now: Duration, request: [u8; 8]) -> Option<[u8; 8]> {
    let cob = protocol::CobId::sdo_rx(node());
    let out = slave.handle_frame(now, &classic::<TestFrame>(cob, &request));
    assert!(out.frames.len() <= 1, "one response at most");
    out.frames.first().map(|f| f.data().try_into().unwrap())
}

/// Run a transfer to its end against the slave.
fn run(slave: &mut Slave<Dictionary>, mut transfer: ClientTransfer) -> Step {
    let mut request = transfer.start();
    for i in 0..100 {
        let response = exchange(slave, ms(i), request).expect("the server answers");
        match transfer.on_response(&response) {
            Step::Send(next) => request = next,
            end => return end,
        }
    }
    panic!("transfer did not end");
}

fn abort_of(payload: Option<[u8; 8]>) -> AbortCode {
    match payload.map(|p| ServerCommand::from_bytes(&p)) {
        Some(Ok(ServerCommand::Abort { code, .. })) => code,
        other => panic!("expected an abort, got {other:?}"),
    }
}

fn bytes(len: usize, seed: u8) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
        .collect()
}

#[test]
fn the_device_name_reads_back_exactly() {
    let mut slave = slave();
    let step = run(&mut slave, ClientTransfer::upload(node(), NAME));
    assert_eq!(step, Step::Done(Some(DEVICE_NAME.as_bytes().to_vec())));
    // A constant string refuses a download, segmented or not.
    let step = run(
        &mut slave,
        ClientTransfer::download(node(), NAME, b"renamed node".to_vec()),
    );
    assert_eq!(
        step,
        Step::Failed {
            error: TransferError::Aborted(AbortCode::READ_ONLY),
            abort: None
        }
    );
}

/// Write `data` (at most 7 bytes) in one segment, though the client machine would send up to
/// four bytes expedited: the response to the segment, or to a refused initiate.
fn segmented_write(slave: &mut Slave<Dictionary>, addr: ObjectAddr, data: &[u8]) -> ServerCommand {
    let initiate = ClientCommand::InitiateDownload {
        addr,
        size: Some(data.len() as u32),
    };
    let ack = exchange(slave, ms(1), initiate.to_bytes()).unwrap();
    if ack != (ServerCommand::InitiateDownload { addr }).to_bytes() {
        return ServerCommand::from_bytes(&ack).unwrap();
    }
    let segment = ClientCommand::DownloadSegment {
        toggle: false,
        data: SegmentData::from_slice(data).unwrap(),
        last: true,
    };
    let response = exchange(slave, ms(2), segment.to_bytes()).unwrap();
    ServerCommand::from_bytes(&response).unwrap()
}

#[test]
fn scalars_go_segmented_too() {
    let mut slave = slave();
    let ack = ServerCommand::DownloadSegment { toggle: false };
    assert_eq!(segmented_write(&mut slave, GAIN, &9u32.to_le_bytes()), ack);
    assert_eq!(slave.od().get(GAIN), Some(Value::U32(9)));
    // The wrong size for a scalar: refused at the initiate.
    assert_eq!(
        segmented_write(&mut slave, GAIN, &[1, 2, 3, 4, 5]),
        ServerCommand::Abort {
            addr: GAIN,
            code: AbortCode::LENGTH_MISMATCH
        }
    );
    assert_eq!(slave.od().get(GAIN), Some(Value::U32(9)));
    // The heartbeat consumer's one-entry-per-node check holds for a segmented write.
    let entry = (127u32 << 16 | 500).to_le_bytes();
    assert_eq!(segmented_write(&mut slave, CONSUMER_1, &entry), ack);
    assert_eq!(
        segmented_write(&mut slave, ObjectAddr::new(0x1016, 2), &entry),
        ServerCommand::Abort {
            addr: ObjectAddr::new(0x1016, 2),
            code: AbortCode::GENERAL_INCOMPATIBILITY
        }
    );
    assert_eq!(slave.consumer().entries().count(), 1);
    assert_eq!(
        slave.od().get(CONSUMER_1),
        Some(Value::U32(127 << 16 | 500))
    );
}

#[test]
fn the_server_times_out_a_silent_client() {
    let mut slave = slave();
    assert_eq!(slave.next_deadline(), None);
    let mut transfer = ClientTransfer::upload(node(), NAME);
    let response = exchange(&mut slave, ms(10), transfer.start()).unwrap();
    let Step::Send(_) = transfer.on_response(&response) else {
        panic!("segmented upload expected");
    };
    assert_eq!(slave.next_deadline(), Some(ms(10) + SERVER_TIMEOUT));
    let out: SlaveOutput<TestFrame> = slave.poll(ms(10) + SERVER_TIMEOUT);
    assert!(out.frames.is_empty(), "not before the deadline has passed");
    let out: SlaveOutput<TestFrame> = slave.poll(ms(11) + SERVER_TIMEOUT);
    let abort = out.frames.first().map(|f| f.data().try_into().unwrap());
    assert_eq!(abort_of(abort), AbortCode::TIMEOUT);
    assert_eq!(slave.next_deadline(), None);
    // The transfer is over: a late segment request is answered as one out of the blue.
    assert_eq!(
        abort_of(exchange(
            &mut slave,
            ms(2000),
            ClientCommand::UploadSegment { toggle: false }.to_bytes()
        )),
        AbortCode::UNKNOWN_COMMAND
    );
}

#[test]
fn a_new_initiate_ends_the_transfer_in_progress() {
    let mut slave = slave();
    let mut first = ClientTransfer::upload(node(), NAME);
    let response = exchange(&mut slave, ms(1), first.start()).unwrap();
    let Step::Send(segment_request) = first.on_response(&response) else {
        panic!("segmented upload expected");
    };
    // Another client request starts over: the old transfer's segment request is refused.
    let step = run(&mut slave, ClientTransfer::upload(node(), GAIN));
    assert_eq!(step, Step::Done(Some(7u32.to_le_bytes().to_vec())));
    assert_eq!(
        abort_of(exchange(&mut slave, ms(5), segment_request)),
        AbortCode::UNKNOWN_COMMAND
    );
}

/// How the test's client breaks the protocol.
#[derive(Debug, Clone, Copy)]
enum Fault {
    /// Flip the toggle bit of segment `k`.
    FlipToggle(usize),
    /// Indicate this many bytes more (or fewer) than it sends.
    WrongSize(i64),
    /// Send segment `k` of the other direction.
    OtherDirection(usize),
}

/// Download `data` into BLOB, breaking the protocol as `fault` says: the abort the server
/// answered with.
fn broken_download(slave: &mut Slave<Dictionary>, data: &[u8], fault: Fault) -> AbortCode {
    let indicated = match fault {
        Fault::WrongSize(delta) => (data.len() as i64 + delta).max(0) as u32,
        _ => data.len() as u32,
    };
    let initiate = ClientCommand::InitiateDownload {
        addr: BLOB,
        size: Some(indicated),
    };
    let ack = exchange(slave, ms(1), initiate.to_bytes());
    assert_eq!(
        ack,
        Some(ServerCommand::InitiateDownload { addr: BLOB }.to_bytes())
    );
    let mut chunks: Vec<&[u8]> = data.chunks(7).collect();
    if chunks.is_empty() {
        chunks.push(&[]);
    }
    for (k, chunk) in chunks.iter().enumerate() {
        let last = k + 1 == chunks.len();
        let toggle = (k % 2 == 1) ^ matches!(fault, Fault::FlipToggle(f) if f == k);
        let request = match fault {
            Fault::OtherDirection(f) if f == k => ClientCommand::UploadSegment { toggle },
            _ => ClientCommand::DownloadSegment {
                toggle,
                data: SegmentData::from_slice(chunk).unwrap(),
                last,
            },
        };
        let response = exchange(slave, ms(2 + k as u64), request.to_bytes());
        match response.map(|r| ServerCommand::from_bytes(&r).unwrap()) {
            Some(ServerCommand::DownloadSegment { toggle: t }) => assert_eq!(t, toggle),
            Some(ServerCommand::Abort { addr, code }) => {
                assert_eq!(addr, BLOB);
                return code;
            }
            other => panic!("unexpected response {other:?}"),
        }
    }
    panic!("the server took a broken download");
}

/// Upload BLOB flipping the toggle of request `k`: the abort the server answered with.
fn broken_upload(slave: &mut Slave<Dictionary>, flip: usize) -> AbortCode {
    let initiate = ClientCommand::InitiateUpload { addr: BLOB };
    let Some(Ok(ServerCommand::InitiateUpload { .. })) =
        exchange(slave, ms(1), initiate.to_bytes()).map(|r| ServerCommand::from_bytes(&r))
    else {
        panic!("segmented upload expected");
    };
    for k in 0..100 {
        let toggle = (k % 2 == 1) ^ (k == flip);
        let request = ClientCommand::UploadSegment { toggle };
        match exchange(slave, ms(2), request.to_bytes()).map(|r| ServerCommand::from_bytes(&r)) {
            Some(Ok(ServerCommand::UploadSegment { last: false, .. })) => {}
            Some(Ok(ServerCommand::Abort { addr, code })) => {
                assert_eq!(addr, BLOB);
                return code;
            }
            other => panic!("unexpected response {other:?}"),
        }
    }
    panic!("the server ignored a flipped toggle");
}

proptest! {
    #[test]
    fn uploads_and_downloads_of_every_length(len in 0usize..=300, seed in any::<u8>()) {
        let mut slave = slave();
        let data = bytes(len, seed);
        let step = run(&mut slave, ClientTransfer::download(node(), BLOB, data.clone()));
        prop_assert_eq!(step, Step::Done(None));
        prop_assert_eq!(slave.od().get_bytes(BLOB), Some(&data[..]));
        let step = run(&mut slave, ClientTransfer::upload(node(), BLOB));
        prop_assert_eq!(step, Step::Done(Some(data)));
        prop_assert!(slave.next_deadline().is_none(), "no transfer left open");
    }

    #[test]
    fn more_than_the_object_holds_is_refused(len in 301usize..=400) {
        let mut slave = slave();
        let step = run(&mut slave, ClientTransfer::download(node(), BLOB, bytes(len, 1)));
        prop_assert_eq!(step, Step::Failed {
            error: TransferError::Aborted(AbortCode::LENGTH_TOO_HIGH),
            abort: None,
        });
        prop_assert_eq!(slave.od().get_bytes(BLOB), Some(&[][..]));
    }

    #[test]
    fn a_client_that_flips_the_toggle_gets_0x05030000(len in 1usize..=300, k in 0usize..50) {
        let mut slave = slave();
        let k = k % len.div_ceil(7);
        prop_assert_eq!(
            broken_download(&mut slave, &bytes(len, 2), Fault::FlipToggle(k)),
            AbortCode::TOGGLE_BIT
        );
        prop_assert_eq!(slave.od().get_bytes(BLOB), Some(&[][..]), "nothing written");
        let len = len.max(5);
        let step = run(&mut slave, ClientTransfer::download(node(), BLOB, bytes(len, 3)));
        prop_assert_eq!(step, Step::Done(None));
        let k = k % len.div_ceil(7);
        prop_assert_eq!(broken_upload(&mut slave, k), AbortCode::TOGGLE_BIT);
    }

    #[test]
    fn a_size_that_does_not_match_gets_0x0607001x(len in 0usize..=300, delta in -20i64..=20) {
        prop_assume!(delta != 0 && len as i64 + delta >= 0);
        let mut slave = slave();
        let code = broken_download(&mut slave, &bytes(len, 4), Fault::WrongSize(delta));
        let expected = if delta > 0 { AbortCode::LENGTH_TOO_LOW } else { AbortCode::LENGTH_TOO_HIGH };
        prop_assert_eq!(code, expected);
        prop_assert_eq!(slave.od().get_bytes(BLOB), Some(&[][..]));
    }

    #[test]
    fn a_segment_of_the_other_direction_gets_0x05040001(len in 1usize..=300, k in 0usize..50) {
        let mut slave = slave();
        let k = k % len.div_ceil(7);
        prop_assert_eq!(
            broken_download(&mut slave, &bytes(len, 5), Fault::OtherDirection(k)),
            AbortCode::UNKNOWN_COMMAND
        );
    }

    #[test]
    fn any_request_bytes_never_panic_the_server(
        requests in proptest::collection::vec(any::<[u8; 8]>(), 1..40),
    ) {
        let mut slave = slave();
        for (i, request) in requests.iter().enumerate() {
            let _ = exchange(&mut slave, ms(i as u64), *request);
        }
        let _: SlaveOutput<TestFrame> = slave.poll(ms(100) + SERVER_TIMEOUT);
        prop_assert!(slave.next_deadline().is_none());
    }
}
