//! A network namespace for tests that must send nothing off the machine (issue 31 part 4):
//! the command prefix that runs a program in a fresh one, and the shell line that brings up
//! its only interface, `lo`, with the multicast route DDS discovery needs.

use std::process::Command;

/// Brings `lo` up, turns multicast on and routes 224.0.0.0/4 to it, then runs `"$@"`
/// (`sh -c NETNS_SETUP sh PROGRAM ARGS...` inside the namespace).
pub const NETNS_SETUP: &str =
    "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec \"$@\"";

/// The first of `unshare -n` (root) and `unshare --net --map-root-user` (unprivileged user
/// namespaces) that works here, probed by bringing `lo` up in a throw-away namespace; or why
/// neither does (for the caller to fail in CI or skip loudly).
pub fn namespace_prefix() -> Result<Vec<&'static str>, String> {
    let mut why = String::new();
    for prefix in [vec!["unshare", "-n"], vec!["unshare", "--net", "--map-root-user"]] {
        let Some((program, args)) = prefix.split_first() else { continue };
        match Command::new(program).args(args).args(["ip", "link", "set", "lo", "up"]).output() {
            Ok(o) if o.status.success() => return Ok(prefix),
            Ok(o) => why.push_str(&format!("`{}`: {}; ", prefix.join(" "), String::from_utf8_lossy(&o.stderr).trim())),
            Err(e) => why.push_str(&format!("`{}`: {e}; ", prefix.join(" "))),
        }
    }
    Err(format!(
        "cannot create a network namespace ({why}); the test must not send DDS traffic off this machine, so it \
         needs `unshare -n` (root) or unprivileged user namespaces, and `ip` (iproute2)"
    ))
}
