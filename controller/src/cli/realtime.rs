//! Real-time scheduling of a deployed loop (`controller run --realtime PRIO [--cpu N]`):
//! SCHED_FIFO at a priority, every page of the process locked in memory, optionally pinned to
//! one CPU. Set before the runtime starts, so that every thread the program creates afterwards
//! inherits it.
//!
//! Only this module asks the kernel for it; what it cannot get is an error naming the missing
//! privilege, never a loop that silently runs at normal priority.

use std::fmt;

/// What the loop asks of the kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Realtime {
    /// SCHED_FIFO priority, 1..=99.
    pub priority: u8,
    /// The one CPU the process may run on.
    pub cpu: Option<usize>,
}

/// Why the kernel refused.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    /// The priority is outside SCHED_FIFO's range.
    #[error("--realtime {0}: expected a SCHED_FIFO priority 1..=99")]
    Priority(u8),
    /// `mlockall` failed.
    #[error("locking the process in memory: {0} (needs root, CAP_IPC_LOCK or RLIMIT_MEMLOCK)")]
    Lock(std::io::Error),
    /// `sched_setscheduler` failed.
    #[error(
        "SCHED_FIFO priority {priority}: {source} (needs root, CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority})"
    )]
    Scheduler {
        priority: u8,
        #[source]
        source: std::io::Error,
    },
    /// `sched_setaffinity` failed.
    #[error("--cpu {cpu}: {source} (this machine has CPUs 0..{available})")]
    Affinity {
        cpu: usize,
        available: usize,
        #[source]
        source: std::io::Error,
    },
}

impl Realtime {
    /// Check the request without asking the kernel.
    ///
    /// # Errors
    /// [`RealtimeError::Priority`] outside 1..=99.
    pub fn new(priority: u8, cpu: Option<usize>) -> Result<Realtime, RealtimeError> {
        if !(1..=99).contains(&priority) {
            return Err(RealtimeError::Priority(priority));
        }
        Ok(Realtime { priority, cpu })
    }

    /// Apply it to the calling process (its calling thread and every thread started later);
    /// returns what the kernel then reports.
    ///
    /// # Errors
    /// The first step the kernel refused; the steps before it are undone (the affinity as it
    /// was, the memory unlocked), so a refusal leaves the process as it started.
    pub fn apply(&self) -> Result<Applied, RealtimeError> {
        let before = Applied::read();
        let result = self.apply_steps();
        if result.is_err() {
            before.restore_affinity();
            // SAFETY: a plain system call; unlocking pages that are not locked is harmless.
            unsafe { libc::munlockall() };
        }
        result
    }

    fn apply_steps(&self) -> Result<Applied, RealtimeError> {
        if let Some(cpu) = self.cpu {
            let available = std::thread::available_parallelism().map_or(1, |n| n.get());
            if cpu >= libc::CPU_SETSIZE as usize {
                return Err(RealtimeError::Affinity {
                    cpu,
                    available,
                    source: std::io::Error::from_raw_os_error(libc::EINVAL),
                });
            }
            // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it (the index
            // is checked above) and sched_setaffinity reads `size_of` bytes of it.
            let result = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            };
            if result != 0 {
                return Err(RealtimeError::Affinity {
                    cpu,
                    available,
                    source: std::io::Error::last_os_error(),
                });
            }
        }
        // SAFETY: plain system calls with flag and value arguments.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            return Err(RealtimeError::Lock(std::io::Error::last_os_error()));
        }
        let param = libc::sched_param {
            sched_priority: i32::from(self.priority),
        };
        // SAFETY: `param` lives across the call, which only reads it.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            return Err(RealtimeError::Scheduler {
                priority: self.priority,
                source: std::io::Error::last_os_error(),
            });
        }
        Ok(Applied::read())
    }
}

/// What the kernel reports for the calling thread after [`Realtime::apply`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Applied {
    /// Scheduling policy (`SCHED_FIFO`, `SCHED_OTHER`, ...).
    pub policy: i32,
    /// Static priority.
    pub priority: i32,
    /// The CPUs the thread may run on.
    pub cpus: Vec<usize>,
}

impl Applied {
    /// Read the calling thread's policy, priority and affinity back from the kernel.
    pub fn read() -> Applied {
        // SAFETY: plain system calls; `param` and `set` are written by the kernel.
        unsafe {
            let mut param = libc::sched_param { sched_priority: 0 };
            let policy = libc::sched_getscheduler(0);
            libc::sched_getparam(0, &mut param);
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            let size = std::mem::size_of::<libc::cpu_set_t>();
            let cpus = if libc::sched_getaffinity(0, size, &mut set) == 0 {
                (0..libc::CPU_SETSIZE as usize)
                    .filter(|&cpu| libc::CPU_ISSET(cpu, &set))
                    .collect()
            } else {
                Vec::new()
            };
            Applied {
                policy,
                priority: param.sched_priority,
                cpus,
            }
        }
    }
}

impl Applied {
    /// Let the calling thread run on these CPUs again (nothing when none were read).
    fn restore_affinity(&self) {
        if self.cpus.is_empty() {
            return;
        }
        // SAFETY: a zeroed cpu_set_t is the empty set; the CPUs were read from one, so each
        // index is below CPU_SETSIZE.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &cpu in &self.cpus {
                libc::CPU_SET(cpu, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        }
    }
}

impl fmt::Display for Applied {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let policy = match self.policy {
            libc::SCHED_FIFO => "SCHED_FIFO".to_owned(),
            libc::SCHED_RR => "SCHED_RR".to_owned(),
            libc::SCHED_OTHER => "SCHED_OTHER".to_owned(),
            other => format!("policy {other}"),
        };
        write!(f, "{policy} priority {}, memory locked, ", self.priority)?;
        match self.cpus.as_slice() {
            [cpu] => write!(f, "on CPU {cpu}"),
            cpus => write!(f, "on {} CPUs", cpus.len()),
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn priorities_outside_sched_fifo_are_refused_before_the_kernel_is_asked() {
        for bad in [0, 100, 255] {
            let e = Realtime::new(bad, None).unwrap_err();
            assert!(matches!(e, RealtimeError::Priority(p) if p == bad));
            assert!(e.to_string().contains("1..=99"), "{e}");
        }
        assert_eq!(
            Realtime::new(40, Some(1)).unwrap(),
            Realtime {
                priority: 40,
                cpu: Some(1)
            }
        );
    }

    #[test]
    fn a_cpu_the_machine_does_not_have_is_named_in_the_error() {
        // Past the kernel's CPU set, and inside it but beyond any machine this runs on (the
        // kernel refuses the empty set). Each in a thread of its own: a refusal changes nothing,
        // and the test thread stays as it was either way.
        for cpu in [100_000, 1000] {
            let e = std::thread::spawn(move || Realtime::new(10, Some(cpu)).unwrap().apply())
                .join()
                .unwrap()
                .unwrap_err();
            assert!(
                matches!(e, RealtimeError::Affinity { cpu: c, .. } if c == cpu),
                "{e}"
            );
            assert!(e.to_string().starts_with(&format!("--cpu {cpu}:")), "{e}");
        }
    }

    /// A refusal undoes what went before it: pinned to CPU 0, then refused SCHED_FIFO (as a
    /// user without the privilege), the thread may run on the CPUs it had again. In a thread
    /// of its own; where the kernel grants it (root) there is nothing to undo and the test
    /// says nothing.
    #[test]
    fn a_refusal_leaves_the_affinity_as_it_was() {
        std::thread::spawn(|| {
            let before = Applied::read();
            match Realtime::new(5, Some(0)).unwrap().apply() {
                Ok(_) => {}
                Err(e) => {
                    assert!(
                        matches!(e, RealtimeError::Scheduler { .. } | RealtimeError::Lock(_)),
                        "{e}"
                    );
                    assert_eq!(Applied::read(), before);
                }
            }
        })
        .join()
        .unwrap();
    }
}
