//! `controller probe --plan`'s conversation against the drive emulator on the simulated bus:
//! a drive with its vendor's factory mapping shows the remap, the configuration run through
//! the same conversation applies it, and a second preview finds nothing to write.

use std::time::Duration;

use bus::sim::{SimBus, SimConfig};
use controller::cli::probe::converse;
use controller::master::DeviceFacts;
use controller::master::boot;
use controller::master::configure::Configure;
use emulator::TruthSource;
use protocol::od::ObjectAddr;
use protocol::sdo::SdoData;

const TIMEOUT: Duration = Duration::from_millis(100);

#[test]
fn a_vendor_drive_previews_its_remap_and_nothing_once_configured() {
    let mut config = rig::Config::default();
    config.drive.factory = rig::DriveFactory::Vendor;
    let plan = controller::plan::plan(&config).unwrap();
    let [drive, ..] = boot::plans(&config, &plan, &DeviceFacts::default());
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .start_paused(true)
        .build()
        .unwrap();
    runtime.block_on(async move {
        let control = SimBus::new(SimConfig::classic(config.bus.control.clone(), 500_000));
        let plant_link = SimBus::new(SimConfig::ideal_fd(config.bus.plant_link.clone()));
        let node = drive_emulator::node(&config).unwrap();
        let emulator = tokio::spawn(emulator::serve(
            node,
            control.port("drive"),
            plant_link.port("drive"),
            TruthSource::Link,
            std::future::pending(),
        ));
        let mut bus = control.port("probe");
        tokio::time::sleep(Duration::from_millis(100)).await;
        let catalogue = &config.catalogue;
        let preview = async |bus: &mut bus::sim::SimPort| {
            let mut step = Configure::preview(drive.clone(), 0);
            converse(bus, catalogue, &mut step, TIMEOUT)
                .await
                .unwrap()
                .unwrap();
            step.writes().to_vec()
        };

        let before: Vec<(ObjectAddr, SdoData)> = preview(&mut bus).await;
        let written = |index: u16| before.iter().any(|(a, _)| a.index.0 == index);
        // RPDO1's mapping (controlword and target), TPDO1's (statusword and velocity),
        // the producer heartbeat the vendor leaves off.
        for index in [0x1600, 0x1A00, 0x1017] {
            assert!(written(index), "no write to 0x{index:04X}: {before:?}");
        }

        let mut configure = Configure::new(drive.clone(), 0);
        let tally = converse(&mut bus, catalogue, &mut configure, TIMEOUT)
            .await
            .unwrap()
            .unwrap();
        assert!(tally.writes > 0);

        let after = preview(&mut bus).await;
        assert_eq!(after, [], "the configured drive still needs writes");
        emulator.abort();
    });
}
