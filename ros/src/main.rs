//! `eddy-ros`: the node. `eddy-ros --help`, and README "On a ROS 2 vessel".

use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use eddy_ros::args::{self, TOPICS};
use eddy_ros::transport;
use eddy_ros::{Node, NodeConfig};

fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let settings = match args::parse(&argv, |k| std::env::var(k).ok()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("eddy-ros: {e}");
            std::process::exit(2);
        }
    };
    let (loaded, crc) = match eddy_ros::load_planner(&settings.planner) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("eddy-ros: {e}");
            std::process::exit(2);
        }
    };
    let mut planner = match loaded.instantiate(0) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("eddy-ros: planner {}: {e:?}", settings.planner.text);
            std::process::exit(2);
        }
    };
    let config = NodeConfig {
        name: settings.name.clone(),
        planner: settings.planner.text.clone(),
        weights_crc32: crc,
        sonar: settings.sonar.clone(),
    };
    eprintln!(
        "eddy-ros: node {} in {}, planner {} (weights CRC-32 {}), domain {}, interfaces {}, clock {}",
        settings.name,
        settings.namespace,
        settings.planner.text,
        crc.map_or("none".into(), |c| format!("{c:08x}")),
        settings.domain_id,
        if settings.interfaces.is_empty() {
            "all".to_owned()
        } else {
            settings.interfaces.iter().map(|a| a.to_string()).collect::<Vec<_>>().join(",")
        },
        if settings.use_sim_time { "/clock (use_sim_time)" } else { "system" },
    );
    for ((default, _), full) in TOPICS.iter().zip(&settings.topics) {
        eprintln!("eddy-ros:   {default} -> {full}");
    }
    let mut node = Node::new(config, &mut *planner);
    let stop = Arc::new(AtomicBool::new(false));
    if settings.exit_with_stdin {
        // End of file on stdin (the parent's end of the pipe closed: it ended, however): stop.
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            let mut stdin = std::io::stdin();
            while matches!(stdin.read(&mut buf), Ok(n) if n > 0) {}
            stop.store(true, Ordering::Relaxed);
        });
    }
    match transport::run(&settings, &mut node, &stop) {
        Ok(_) => {}
        Err(e) => {
            eprintln!("eddy-ros: {e}");
            std::process::exit(1);
        }
    }
}
