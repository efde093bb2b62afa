//! Who holds a lease, in a form that tells later whether that holder is still alive.
//!
//! A worker's lease owner is `{nonce}:{boot}:{pid}:{start}:{host}/{worker}`: a random nonce
//! (unique per server start), the kernel's boot id, the server's process id and start time (in
//! clock ticks since boot, `/proc/PID/stat` field 22: a pid is reused, the pair is not within one
//! boot) and the host name. A server on the same host that finds a running job whose owner's
//! process is gone (no such pid, a zombie, another process under that pid, or the host rebooted
//! since) expires that lease at once instead of waiting out `lease_s` after a `kill -9`.
//! Owners on other hosts, or written where `/proc` is not available, are never judged: their
//! leases expire as before.

use std::fs;

/// What is known about the process that holds a lease.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Holder {
    /// This very process.
    Us,
    /// A process on this host that still runs.
    Alive,
    /// A process on this host that no longer runs: its lease can be taken now.
    Dead,
    /// Another host, or an owner string without a process identity: wait for the lease.
    Unknown,
}

/// This process's identity as written into its lease owners.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProcessId {
    pub boot: String,
    pub pid: u32,
    /// Start time in clock ticks since boot (`/proc/PID/stat` field 22).
    pub start: u64,
    pub host: String,
}

impl ProcessId {
    /// This process, when `/proc` tells (Linux); else `None`.
    pub fn current() -> Option<ProcessId> {
        let pid = std::process::id();
        Some(ProcessId {
            boot: read_trimmed("/proc/sys/kernel/random/boot_id")?,
            pid,
            start: process_start(pid)?.0,
            host: read_trimmed("/proc/sys/kernel/hostname")?,
        })
    }
}

/// The lease-owner prefix of a server start (`nonce` unique per start); without a process
/// identity the owner is the nonce alone (and is never judged).
pub fn instance(nonce: &str, me: Option<&ProcessId>) -> String {
    match me {
        Some(p) => format!("{nonce}:{}:{}:{}:{}", p.boot, p.pid, p.start, p.host),
        None => nonce.to_string(),
    }
}

/// The process identity in a lease owner written by [`instance`] (`/{worker}` suffix allowed).
pub fn parse(owner: &str) -> Option<ProcessId> {
    let head = owner.rsplit_once('/').map_or(owner, |(h, _)| h);
    let mut it = head.splitn(5, ':');
    let _nonce = it.next()?;
    let boot = it.next()?.to_string();
    let pid = it.next()?.parse().ok()?;
    let start = it.next()?.parse().ok()?;
    let host = it.next()?.to_string();
    if boot.is_empty() || host.is_empty() {
        return None;
    }
    Some(ProcessId {
        boot,
        pid,
        start,
        host,
    })
}

/// Whether the holder of a lease owned by `owner` still runs, as seen from process `me`;
/// `probe(pid)` reads that pid's start time and state letter (`/proc/PID/stat`).
pub fn holder_with(
    owner: &str,
    me: &ProcessId,
    probe: impl Fn(u32) -> Option<(u64, char)>,
) -> Holder {
    let Some(p) = parse(owner) else {
        return Holder::Unknown;
    };
    if p.host != me.host {
        return Holder::Unknown;
    }
    if p.boot != me.boot {
        // The same host booted again since: every process of the old boot is gone.
        return Holder::Dead;
    }
    if p.pid == me.pid && p.start == me.start {
        return Holder::Us;
    }
    match probe(p.pid) {
        None => Holder::Dead,
        Some((_, 'Z' | 'X')) => Holder::Dead,
        Some((start, _)) if start != p.start => Holder::Dead,
        Some(_) => Holder::Alive,
    }
}

/// [`holder_with`] reading `/proc`.
pub fn holder(owner: &str, me: &ProcessId) -> Holder {
    holder_with(owner, me, process_start)
}

/// A process's start time (clock ticks since boot) and state letter from `/proc/PID/stat`.
fn process_start(pid: u32) -> Option<(u64, char)> {
    let stat = fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // `pid (comm) state ppid …`: comm may hold spaces and parentheses, so split after the last
    // ')'. The state is field 3, the start time field 22.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let state = fields.first()?.chars().next()?;
    let start = fields.get(19)?.parse().ok()?;
    Some((start, state))
}

/// A one-line `/proc` file, when it has a value that fits an owner's field (no ':' or '/').
fn read_trimmed(path: &str) -> Option<String> {
    let s = fs::read_to_string(path).ok()?.trim().to_string();
    (!s.is_empty() && !s.contains([':', '/'])).then_some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn me() -> ProcessId {
        ProcessId {
            boot: "b1".into(),
            pid: 40,
            start: 1000,
            host: "cell-7".into(),
        }
    }

    #[test]
    fn an_owner_round_trips_through_its_string() {
        let owner = format!("{}/3", instance("n0nce", Some(&me())));
        assert_eq!(owner, "n0nce:b1:40:1000:cell-7/3");
        assert_eq!(parse(&owner), Some(me()));
        // Old owners (a nonce alone) and test owners carry no process identity.
        assert_eq!(parse("0123abcd/0"), None);
        assert_eq!(parse("w1"), None);
        assert_eq!(instance("n0nce", None), "n0nce");
    }

    #[test]
    fn only_a_holder_on_this_host_whose_process_is_gone_is_dead() {
        let alive = |pid: u32| match pid {
            41 => Some((2000, 'S')),
            42 => Some((2000, 'Z')),
            43 => Some((9999, 'R')),
            _ => None,
        };
        let judge = |owner: &str| holder_with(owner, &me(), alive);
        assert_eq!(judge("x:b1:40:1000:cell-7/0"), Holder::Us);
        assert_eq!(judge("x:b1:41:2000:cell-7/0"), Holder::Alive);
        assert_eq!(judge("x:b1:42:2000:cell-7/0"), Holder::Dead, "a zombie");
        assert_eq!(judge("x:b1:43:2000:cell-7/0"), Holder::Dead, "pid reused");
        assert_eq!(judge("x:b1:44:2000:cell-7/0"), Holder::Dead, "no such pid");
        // A restarted container's server is pid 1 again, with another start time.
        assert_eq!(judge("x:b1:40:999:cell-7/1"), Holder::Dead);
        assert_eq!(judge("x:b0:41:2000:cell-7/0"), Holder::Dead, "rebooted");
        assert_eq!(judge("x:b1:44:2000:cell-8/0"), Holder::Unknown);
        assert_eq!(judge("x:b0:44:2000:cell-8/0"), Holder::Unknown);
        assert_eq!(judge("0123abcd/0"), Holder::Unknown);
    }

    #[test]
    fn this_process_reads_as_itself_and_alive_to_a_sibling() {
        let Some(me) = ProcessId::current() else {
            return; // no /proc here
        };
        let owner = instance("n", Some(&me));
        assert_eq!(holder(&owner, &me), Holder::Us);
        let sibling = ProcessId {
            pid: 1,
            ..me.clone()
        };
        // From another process (pid 1 here only in this test), this one runs.
        assert_eq!(holder(&owner, &sibling), Holder::Alive);
    }
}
