//! `eddy-ros`: the node. `eddy-ros --help`, and README "On a ROS 2 vessel".

use std::sync::atomic::AtomicBool;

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
    let stop = AtomicBool::new(false);
    match transport::run(&settings, &mut node, &stop) {
        Ok(_) => {}
        Err(e) => {
            eprintln!("eddy-ros: {e}");
            std::process::exit(1);
        }
    }
}
