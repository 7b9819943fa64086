//! `plantnav_node --config FILE.toml [--rerun FILE.rrd | URL]`: the plantnav ROS 2 node. Runs until
//! SIGINT or SIGTERM; `RUST_LOG` sets the log level (default `info`, with
//! ONNX Runtime and DDS at `warn`), and `ROS_DOMAIN_ID` the DDS domain. Logs
//! go to stderr, coloured only on a terminal.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Parser;
use plantnav_ros2::config::NodeConfig;
use plantnav_ros2::node::PlantnavNode;

#[derive(Parser)]
#[command(about = "plantnav as a ROS 2 node")]
struct Args {
    /// The node's config file (see config/plantnav_node.toml).
    #[arg(long)]
    config: PathBuf,
    /// Record every stage in Rerun: an `.rrd` file or a viewer's URL
    /// (`rerun+http://127.0.0.1:9876/proxy`); overrides the config's `rerun`.
    #[arg(long)]
    rerun: Option<String>,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,rustdds=warn,ort=warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let args = Args::parse();
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("plantnav_node: cannot install the signal handler: {e}");
            return ExitCode::FAILURE;
        }
    }
    let node = NodeConfig::load(&args.config)
        .map(|c| NodeConfig { rerun: args.rerun.clone().or(c.rerun.clone()), ..c })
        .and_then(PlantnavNode::start);
    match node {
        Ok(mut node) => {
            let stats = node.run(&stop);
            eprintln!("plantnav_node: stopped: {stats:?}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("plantnav_node: {e}");
            ExitCode::FAILURE
        }
    }
}
