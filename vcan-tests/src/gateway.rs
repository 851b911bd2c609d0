//! A controller on another host: its own network namespace, joined to the control bus by a
//! vxcan pair and the kernel's CAN gateway (`cangw`), as a node on a second machine would be
//! joined through a gateway.
//!
//! ```text
//! root namespace                               namespace <ns>
//! vcan0 ──cangw──▶ vxcan0 ═══ vxcan pair ═══ vxcan1   (controller run --iface vxcan1)
//! vcan0 ◀──cangw── vxcan0
//! ```
//!
//! Both rules echo what they route (`-e`), so that the sockets on the destination (candump,
//! the emulators) see it as a frame on that bus. The rule into vcan0 also allows routing to the
//! frame's incoming interface (`-i`): the kernel compares interface indexes without their
//! namespace, and vxcan1 inside the namespace can have vcan0's index (both are often 2), which
//! would make the gateway drop every frame from the controller as one it must not send back.
//! A frame routed once is not routed again (the kernel's hop limit), so the two rules cannot
//! loop. The root end vxcan0 carries exactly the frames that cross the gateway, at the instant
//! they cross: a candump there against one on vcan0 measures the hop.

use std::process::Command;

use crate::env::tool;

/// The gateway set up, removed again when dropped.
#[derive(Debug)]
pub struct Gateway {
    /// The namespace the far end lives in.
    pub namespace: String,
    /// The bus the gateway joins (root namespace).
    pub bus: String,
    /// The vxcan end in the root namespace.
    pub near: String,
    /// The vxcan end inside the namespace: the interface the far program uses.
    pub far: String,
}

fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let output = Command::new(tool(program))
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {program}: {e}"))?;
    if output.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{program} {}` failed ({}): {}",
            args.join(" "),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ))
    }
}

impl Gateway {
    /// Create namespace `namespace`, a vxcan pair `near`/`far` (the far end moved into the
    /// namespace and up there), and the two gateway rules between `bus` and `near`.
    ///
    /// # Panics
    /// Not root, or the kernel lacks network namespaces, vxcan or can-gw (the message names
    /// the step).
    pub fn new(bus: &str, namespace: &str, near: &str, far: &str) -> Gateway {
        for module in ["vxcan", "can-gw"] {
            // Built in or already loaded is as good: the steps below fail if it is missing.
            let _ = run("modprobe", &[module]);
        }
        let gateway = Gateway {
            namespace: namespace.to_owned(),
            bus: bus.to_owned(),
            near: near.to_owned(),
            far: far.to_owned(),
        };
        // A namespace or pair left by an aborted run would make the steps below fail.
        gateway.remove();
        let steps: [(&str, Vec<&str>); 6] = [
            ("ip", vec!["netns", "add", namespace]),
            (
                "ip",
                vec![
                    "link", "add", near, "type", "vxcan", "peer", "name", far, "netns", namespace,
                ],
            ),
            ("ip", vec!["link", "set", near, "up"]),
            (
                "ip",
                vec!["netns", "exec", namespace, "ip", "link", "set", far, "up"],
            ),
            ("cangw", vec!["-A", "-s", bus, "-d", near, "-e"]),
            ("cangw", vec!["-A", "-s", near, "-d", bus, "-e", "-i"]),
        ];
        for (program, args) in steps {
            run(program, &args).unwrap_or_else(|e| panic!("setting up the gateway: {e}"));
        }
        gateway
    }

    /// `command` run inside the namespace (`ip netns exec`), with its arguments and
    /// environment.
    pub fn wrap(&self, command: &Command) -> Command {
        let mut wrapped = Command::new(tool("ip"));
        wrapped
            .args(["netns", "exec", &self.namespace])
            .arg(command.get_program())
            .args(command.get_args());
        for (key, value) in command.get_envs() {
            match value {
                Some(value) => wrapped.env(key, value),
                None => wrapped.env_remove(key),
            };
        }
        wrapped
    }

    /// The gateway's rules as `cangw -L` lists them, with their frame counts.
    pub fn rules(&self) -> String {
        Command::new(tool("cangw"))
            .arg("-L")
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_else(|e| format!("cannot run cangw -L: {e}"))
    }

    /// Remove the rules, the pair (deleting one end deletes both) and the namespace; what is
    /// already gone is fine.
    fn remove(&self) {
        let _ = run("cangw", &["-D", "-s", &self.bus, "-d", &self.near, "-e"]);
        let _ = run(
            "cangw",
            &["-D", "-s", &self.near, "-d", &self.bus, "-e", "-i"],
        );
        let _ = run("ip", &["link", "delete", &self.near]);
        let _ = run("ip", &["netns", "delete", &self.namespace]);
    }
}

impl Drop for Gateway {
    fn drop(&mut self) {
        self.remove();
    }
}
