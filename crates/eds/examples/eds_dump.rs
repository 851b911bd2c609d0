//! Print a summary of an EDS or DCF file: identity, object count, PDO-mappable entries, warnings.

use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: eds_dump FILE.eds");
        return ExitCode::from(2);
    };
    let eds = match eds::Eds::from_path(&path) {
        Ok(eds) => eds,
        Err(e) => {
            eprintln!("{path}: {e}");
            return ExitCode::FAILURE;
        }
    };
    let info = eds.device_info();
    println!(
        "{path}: {} {} ({}), {} objects, {} entries",
        info.vendor_name.as_deref().unwrap_or("?"),
        info.product_name.as_deref().unwrap_or("?"),
        if eds.is_dcf() { "DCF" } else { "EDS" },
        eds.objects().count(),
        eds.entries().count()
    );
    for entry in eds.entries() {
        let rpdo = entry.may_map_to_rpdo();
        let tpdo = entry.may_map_to_tpdo();
        if rpdo || tpdo {
            println!(
                "  0x{:04X}:{:02X} {:<16} {:<5} {}{} {}",
                entry.index,
                entry.sub,
                entry.data_type.to_string(),
                entry.access,
                if rpdo { "R" } else { "-" },
                if tpdo { "T" } else { "-" },
                entry.name
            );
        }
    }
    for warning in eds.warnings() {
        println!("warning: {warning}");
    }
    ExitCode::SUCCESS
}
