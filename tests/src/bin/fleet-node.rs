//! One farsight server as its own process, for the fleet tests (which kill it with
//! SIGKILL): the real service (`RunningService`) joined to a Zenoh router as a client,
//! with the tests' fake processor so that its speed does not depend on the machine.
//!
//! `fleet-node --connect ENDPOINT --id HEX --workers N --delay-ms MS [--pipeline]` (the
//! real learning cycle instead of the fake processor, for the fleet bench) prints
//! `ready http://ADDR ID` (ID: its fleet id) once it has joined the fleet, then serves until killed (or until
//! its standard input closes, so that it cannot outlive a test that forgot it).

use std::io::Read as _;
use std::time::Duration;

use farsight_core::pipeline::FrameLimits;
use farsight_server::service::RunningService;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::{PATIENT_TX, fake_processor, test_config};
use farsight_zenoh_config::{ZenohArgs, ZenohMode};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .unwrap_or_else(|| panic!("fleet-node: missing {name}"))
            .clone()
    };
    let workers: usize = flag("--workers").parse().expect("--workers N");
    let delay = Duration::from_millis(flag("--delay-ms").parse().expect("--delay-ms MS"));
    let mut config = test_config(workers);
    // Room for one queued frame of every vehicle of the tests (12): a burst of frames of
    // many vehicles must not overflow the queue (which drops the frame, counted in the
    // vehicle's next result, so the last frames of a stream would go unanswered).
    config.queue_capacity = 32;
    config.zenoh = Some(ZenohArgs {
        mode: Some(ZenohMode::Client),
        connect: vec![flag("--connect")],
        overrides: vec![format!("id=\"{}\"", flag("--id")), PATIENT_TX.to_owned()],
        ..ZenohArgs::default()
    });
    let runtime = tokio::runtime::Runtime::new().expect("a tokio runtime");
    runtime.block_on(async {
        let factory = if args.iter().any(|a| a == "--pipeline") {
            pipeline_factory(FrameLimits::default())
        } else {
            fake_processor(delay)
        };
        let service = RunningService::start(config, factory)
            .await
            .expect("the service starts");
        let id = &service.fleet().expect("zenoh is on").me().id;
        println!("ready http://{} {id}", service.http_addr());
        // Serve until the test closes our standard input (or kills us).
        tokio::task::spawn_blocking(|| {
            let _ = std::io::stdin().read_to_end(&mut Vec::new());
        })
        .await
        .expect("the stdin watcher");
        service.shutdown().await.expect("clean shutdown");
    });
}
