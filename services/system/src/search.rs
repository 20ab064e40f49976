//! One search with every service embedded (`sarp search`): the hub and the sessions, the
//! processes started in order, the wait until all are up, the task driven to its end with the
//! faults asked for, and the shut-down that lets the monitor and the recorder have every
//! message.

use crate::{
    drive_task, first_stopped, join_all, peer_args, plan_task, sim_robot_of, spawn_base_station,
    via_router, BaseContexts, BaseStationSettings, Departures, PlannedTask, Running, SearchConfig,
    SearchReport, StepRow, SystemSetup, TaskRun, MALFORMED_INPUTS, READY_TIMEOUT, SHUTDOWN_TIMEOUT,
};
use anyhow::{bail, Context};
use recorder::{Recorder, RecorderOptions};
use sarp_bus::service::{ServiceContext, Shutdown, ShutdownTrigger};
use sarp_bus::{Bus, LivelinessToken, ZenohArgs};
use sarp_wire::keys::Keys;
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

/// Runs one search with every service embedded. `on_row` sees each decision as it is made.
pub async fn run_search(
    config: &SearchConfig,
    setup: Arc<SystemSetup>,
    on_row: impl FnMut(&StepRow),
) -> anyhow::Result<SearchReport> {
    let planned = plan_task(
        &setup,
        &config.scene,
        config.target.as_deref(),
        config.robots,
        config.seed,
    )?;
    let (trigger, shutdown) = Shutdown::new();
    let s = Sessions::open(config, shutdown).await?;
    let recorder = match &config.record {
        Some(path) => Some(EmbeddedRecorder::start(&s, config, &setup, path).await?),
        None => None,
    };
    let mut procs = Processes::default();
    s.start_base_station(&mut procs, config, &setup).await?;
    match &config.ros2 {
        Some(bridge) => {
            s.start_ros2_robots(&mut procs, &setup, &planned, bridge)
                .await?
        }
        None => s.start_robots(&mut procs, &setup, &planned).await?,
    }
    let monitor = EmbeddedMonitor::start(&s, config, &setup).await?;
    let others = s.wait_ready(&procs, recorder.is_some()).await?;
    let recorder_sees = match &recorder {
        Some(r) => Some(Departures::watch(&r.bus, &s.keys.alive_all()).await?),
        None => None,
    };
    if config.inject_malformed {
        s.inject_malformed(&planned.spec.robots[0]).await?;
    }
    let run = drive(&s.hub, config, &planned, &procs, on_row).await?;
    let graph = s
        .hub
        .query_snapshot(Duration::from_secs(2))
        .await?
        .map(|e| e.body);
    let statuses = procs
        .running
        .iter()
        .map(|r| (r.name.clone(), r.counters.status(&r.name, "0", 0.0)))
        .collect();
    trigger.trigger();
    // The search's outcome is the task's; a service that ended badly is logged.
    join_all(procs.running).await;
    // The monitor's summary counts everything the others sent, their last status included.
    let monitor_summary = monitor.finish(&others).await;
    let messages_recorded = match recorder {
        Some(r) => {
            let mut everyone = others;
            everyone.push(s.keys.service_alive("fleet-monitor", "0"));
            r.finish(recorder_sees, &everyone).await?
        }
        None => 0,
    };
    s.hub.close().await;
    Ok(SearchReport::of(config, &planned, run, graph, statuses)
        .with(monitor_summary, messages_recorded))
}

/// The hub and how every other session reaches it.
struct Sessions {
    hub: Bus,
    keys: Keys,
    /// Embedded, the base station's services (relay, fusion, inference, policy) share the
    /// hub's session, as services in one process should: a message between two of them is
    /// handed over in the process, and a robot's observation crosses one link to reach them
    /// (each of the four hops of a detection round crossed two, client to hub to client).
    /// Through a router every session is a client, as in a deployment.
    share_hub: bool,
    /// What a session of its own is opened with.
    client: ZenohArgs,
    shutdown: Shutdown,
}

impl Sessions {
    async fn open(config: &SearchConfig, shutdown: Shutdown) -> anyhow::Result<Self> {
        let share_hub = !via_router(&config.zenoh);
        let (hub, client) = if share_hub {
            let (hub, endpoint) = Bus::open_on_a_free_port("sarp-search", |endpoint| {
                peer_args(&config.zenoh, vec![endpoint.to_owned()], vec![])
            })
            .await?;
            (hub, peer_args(&config.zenoh, vec![], vec![endpoint]))
        } else {
            // Every session a client of the given router(s), as in a deployment.
            let mut a = config.zenoh.clone();
            a.no_multicast_scouting = true;
            (Bus::open(&a, "sarp-search").await?, a)
        };
        Ok(Self {
            keys: hub.keys().clone(),
            hub,
            share_hub,
            client,
            shutdown,
        })
    }

    /// A context on a session of its own.
    async fn own(
        &self,
        name: &str,
        instance: &str,
        shutdown: Shutdown,
    ) -> anyhow::Result<ServiceContext> {
        let bus = Bus::open(&self.client, &format!("{name}.{instance}")).await?;
        Ok(ServiceContext::new(bus, name, instance, shutdown))
    }

    /// A base-station service's context: on the hub's session when shared, else its own.
    async fn base(&self, name: &str) -> anyhow::Result<ServiceContext> {
        if self.share_hub {
            let bus = self.hub.share(&format!("{name}.0"))?;
            Ok(ServiceContext::new(bus, name, "0", self.shutdown.clone()))
        } else {
            self.own(name, "0", self.shutdown.clone()).await
        }
    }

    async fn start_base_station(
        &self,
        procs: &mut Processes,
        config: &SearchConfig,
        setup: &SystemSetup,
    ) -> anyhow::Result<()> {
        let contexts = BaseContexts {
            relay: self.base("perception-relay").await?,
            fusion: self.base("graph-fusion").await?,
            inference: self.base("inference").await?,
            policy: self.base("policy").await?,
        };
        let settings = BaseStationSettings {
            policy: config.policy.clone(),
            ..Default::default()
        };
        procs
            .running
            .extend(spawn_base_station(contexts, setup, settings));
        Ok(())
    }

    /// The task's simulated robots, each on a session of its own; each can be stopped on its
    /// own (fault injection), and stops with the rest.
    async fn start_robots(
        &self,
        procs: &mut Processes,
        setup: &SystemSetup,
        planned: &PlannedTask,
    ) -> anyhow::Result<()> {
        for r in &planned.spec.robots {
            let (robot_trigger, robot_shutdown) = Shutdown::new();
            {
                let (all, t) = (self.shutdown.clone(), robot_trigger.clone());
                tokio::spawn(async move {
                    all.wait().await;
                    t.trigger();
                });
            }
            procs.robot_triggers.insert(r.clone(), robot_trigger);
            let bus = Bus::open(&self.client, &format!("sim-robot.{r}")).await?;
            let ctx = ServiceContext::for_robot(bus, "sim-robot", r, robot_shutdown);
            let (sim, settings) = sim_robot_of(setup, planned, r);
            procs.running.push(Running {
                name: format!("sim-robot/{r}"),
                counters: ctx.counters.clone(),
                handle: tokio::spawn(async move { Ok(sim_robot::run(ctx, sim, settings).await?) }),
            });
        }
        Ok(())
    }

    /// Every robot as a simulated ROS 2 robot on a session of its own, and a `ros2-bridge` on
    /// another standing in for it on the sarp side (named `sim-robot/<r>` among the processes:
    /// the bridge declares the robot's token once its pose comes).
    async fn start_ros2_robots(
        &self,
        procs: &mut Processes,
        setup: &SystemSetup,
        planned: &PlannedTask,
        bridge: &ros2_bridge::BridgeSettings,
    ) -> anyhow::Result<()> {
        let world = Arc::new(ros2_bridge::BridgeWorld::of(setup.world.clone()));
        // The fleet's views for RViz, as the bridge process publishes them.
        let views_bus = Bus::open(&self.client.with_timestamping(), "ros2-bridge.views").await?;
        let (maps, views_stop) = (
            Some(recorder::foxglove::map_source(setup.world.clone())),
            self.shutdown.clone(),
        );
        let domain = bridge.domain;
        tokio::spawn(async move {
            if let Err(e) = ros2_bridge::views::run(&views_bus, domain, maps, views_stop).await {
                tracing::error!("the ROS 2 views stopped: {e:#}");
            }
        });
        for r in &planned.spec.robots {
            let (robot_trigger, robot_shutdown) = Shutdown::new();
            {
                let (all, t) = (self.shutdown.clone(), robot_trigger.clone());
                tokio::spawn(async move {
                    all.wait().await;
                    t.trigger();
                });
            }
            procs.robot_triggers.insert(r.clone(), robot_trigger);
            let namespace = format!("/{r}");
            let (sim, settings) = sim_robot_of(setup, planned, r);
            let ros = sim_robot::ros2::Ros2SimSettings::new(r, &namespace);
            let spec = planned.spec.clone();
            let nav_bus = Bus::open(&self.client, &format!("sim-nav.{r}")).await?;
            let nav_stop = robot_shutdown.clone();
            tokio::spawn(async move {
                let ran = sim_robot::run_ros2(&nav_bus, sim, settings, ros, spec, nav_stop).await;
                if let Err(e) = ran {
                    tracing::error!("simulated ROS 2 robot stopped: {e:#}");
                }
            });
            let bus = Bus::open(&self.client, &format!("ros2-bridge.{r}")).await?;
            let ctx = ServiceContext::for_robot(bus, "ros2-bridge", r, robot_shutdown);
            let binding = ros2_bridge::RobotBinding {
                id: r.clone(),
                namespace,
            };
            let (world, scene, bridge) =
                (world.clone(), planned.spec.scene.clone(), bridge.clone());
            procs.running.push(Running {
                name: format!("sim-robot/{r}"),
                counters: ctx.counters.clone(),
                handle: tokio::spawn(async move {
                    Ok(ros2_bridge::run(ctx, &world, &scene, binding, bridge).await?)
                }),
            });
        }
        Ok(())
    }

    /// Waits until the hub has seen the token of every process started, by name: each
    /// declares it after its subscriptions and queryables (and, opening after the ones before
    /// it, has theirs), so the declarations have reached the hub's session too. Returns the
    /// tokens of all but the monitor and the recorder: those whose departure those two wait
    /// for at the end.
    async fn wait_ready(&self, procs: &Processes, recorder: bool) -> anyhow::Result<Vec<String>> {
        let keys = &self.keys;
        let others: Vec<String> = procs
            .running
            .iter()
            .map(|r| match r.name.strip_prefix("sim-robot/") {
                Some(robot) => keys.robot_alive(robot),
                None => keys.service_alive(&r.name, "0"),
            })
            .collect();
        let mut expected = others.clone();
        expected.push(keys.service_alive("fleet-monitor", "0"));
        if recorder {
            expected.push(keys.service_alive("recorder", "0"));
        }
        tokio::select! {
            up = self.hub.wait_alive(&expected, READY_TIMEOUT) => up?,
            name = first_stopped(&procs.running) => bail!("{name} stopped during start-up"),
        }
        Ok(others)
    }

    /// Fault injection: malformed perception input on `robot`'s raw key, before the task.
    async fn inject_malformed(&self, robot: &str) -> anyhow::Result<()> {
        let key = self.keys.perception_raw(robot);
        // A shared session's relay subscribed before its token, which was waited for.
        if !self.share_hub {
            self.hub.wait_for_subscribers(&key, READY_TIMEOUT).await?;
        }
        for (what, encoding, bytes) in MALFORMED_INPUTS {
            tracing::info!(key, what, "fault injection: malformed perception input");
            self.hub
                .put_raw(
                    &key,
                    bytes.to_vec(),
                    sarp_bus::bus::ZEncoding::from(encoding),
                )
                .await?;
        }
        Ok(())
    }
}

/// The processes started, and the robots' own stop triggers.
#[derive(Default)]
struct Processes {
    running: Vec<Running>,
    robot_triggers: BTreeMap<String, ShutdownTrigger>,
}

/// The recorder on a session of its own: it starts first and stops last.
struct EmbeddedRecorder {
    recorder: Recorder,
    token: LivelinessToken,
    bus: Bus,
}

impl EmbeddedRecorder {
    async fn start(
        s: &Sessions,
        config: &SearchConfig,
        setup: &SystemSetup,
        path: &std::path::Path,
    ) -> anyhow::Result<Self> {
        let bus = Bus::open(&s.client, "recorder").await?;
        let mut opts = RecorderOptions::new(path);
        opts.keys = vec![s.keys.all(), s.keys.alive_all()];
        if config.foxglove {
            opts.foxglove = Some(recorder::FoxgloveOptions {
                world: Some(setup.world.clone()),
            });
        }
        // Returns once its subscriptions are declared; the token, declared after them, tells
        // everyone else (see `Sessions::wait_ready`).
        let recorder = Recorder::start(&bus, &opts).await?;
        let token = bus
            .declare_token(&s.keys.service_alive("recorder", "0"))
            .await?;
        Ok(Self {
            recorder,
            token,
            bus,
        })
    }

    /// Once every one of `everyone` has gone (their last messages are in), closes the file;
    /// the messages written.
    async fn finish(self, seen: Option<Departures>, everyone: &[String]) -> anyhow::Result<u64> {
        if let Some(seen) = seen {
            seen.wait_gone(everyone, SHUTDOWN_TIMEOUT, "the recorder")
                .await;
        }
        drop(self.token);
        let stats = self.recorder.finish().await?;
        self.bus.close().await;
        Ok(stats.written)
    }
}

/// The fleet monitor, on a session of its own, stopped after the rest once it has their last
/// messages.
struct EmbeddedMonitor {
    trigger: ShutdownTrigger,
    handle: tokio::task::JoinHandle<Result<serde_json::Value, sarp_bus::BusError>>,
    /// The others going, as its session sees them.
    sees: Departures,
}

impl EmbeddedMonitor {
    async fn start(
        s: &Sessions,
        config: &SearchConfig,
        setup: &SystemSetup,
    ) -> anyhow::Result<Self> {
        let (trigger, shutdown) = Shutdown::new();
        let ctx = s.own("fleet-monitor", "0", shutdown).await?;
        let bus = ctx.bus.clone();
        let mut views = fleet_monitor::Views::default();
        if let Some(l) = &config.foxglove_ws {
            let listener = l
                .try_clone()
                .and_then(|l| {
                    l.set_nonblocking(true)?;
                    tokio::net::TcpListener::from_std(l)
                })
                .context("--foxglove-ws: using the listener")?;
            let options = fleet_monitor::foxglove_ws::LiveOptions {
                maps: Some(recorder::foxglove::map_source(setup.world.clone())),
                name: "sarp search".into(),
                ..Default::default()
            };
            views.foxglove_ws = Some((listener, options));
        }
        let settings = fleet_monitor::MonitorSettings {
            summary_period_ms: 500,
            print: false,
            ..Default::default()
        };
        let handle = tokio::spawn(fleet_monitor::run_with_views(ctx, settings, views));
        let sees = Departures::watch(&bus, &s.keys.alive_all()).await?;
        Ok(Self {
            trigger,
            handle,
            sees,
        })
    }

    /// Once every one of `others` has gone, stops the monitor; its last summary (null if it
    /// failed).
    async fn finish(self, others: &[String]) -> serde_json::Value {
        self.sees
            .wait_gone(others, SHUTDOWN_TIMEOUT, "the fleet monitor")
            .await;
        self.trigger.trigger();
        match tokio::time::timeout(SHUTDOWN_TIMEOUT, self.handle).await {
            Ok(Ok(Ok(s))) => s,
            _ => serde_json::Value::Null,
        }
    }
}

/// Drives the task, stopping the robot `--drop-robot` names once it has its command of that
/// step; any other process that stops ends the search with an error.
async fn drive(
    hub: &Bus,
    config: &SearchConfig,
    planned: &PlannedTask,
    procs: &Processes,
    mut on_row: impl FnMut(&StepRow),
) -> anyhow::Result<TaskRun> {
    let drop = config.drop_robot.clone().map(|(robot, step)| {
        let trigger = procs.robot_triggers.get(&robot).cloned();
        (robot, step, trigger)
    });
    let dropped = RefCell::new(Vec::<String>::new());
    let row = |row: &StepRow| {
        on_row(row);
        let Some((robot, at, trigger)) = &drop else {
            return;
        };
        let mut dropped = dropped.borrow_mut();
        if *robot == row.robot && row.step >= *at && !dropped.contains(robot) {
            tracing::warn!(
                robot,
                step = row.step,
                "fault injection: stopping the robot"
            );
            if let Some(t) = trigger {
                t.trigger();
            }
            dropped.push(robot.clone());
        }
    };
    let failed = || {
        let dropped = dropped.borrow();
        procs
            .running
            .iter()
            .find(|r| {
                r.handle.is_finished()
                    && !dropped.iter().any(|d| r.name == format!("sim-robot/{d}"))
            })
            .map(|r| r.name.clone())
    };
    drive_task(hub, &planned.spec, config.timeout, row, failed).await
}

impl SearchReport {
    fn of(
        config: &SearchConfig,
        planned: &PlannedTask,
        run: TaskRun,
        graph: Option<sarp_wire::GraphSnapshot>,
        statuses: BTreeMap<String, sarp_wire::Status>,
    ) -> Self {
        let TaskRun {
            outcome,
            rows,
            lost,
        } = run;
        Self {
            found: outcome
                .reported_location
                .is_some_and(|j| planned.truth.contains(&j)),
            reported_location: outcome.reported_location,
            true_location: planned.truth.clone(),
            total_cost: outcome.total_cost,
            steps: outcome.steps,
            robots: config.robots,
            messages_recorded: 0,
            target: planned.spec.target.clone(),
            scene: planned.spec.scene.clone(),
            placement: planned.placement,
            reason: outcome.reason,
            rows,
            graph,
            statuses,
            monitor_summary: serde_json::Value::Null,
            lost,
        }
    }

    fn with(mut self, monitor_summary: serde_json::Value, messages_recorded: u64) -> Self {
        self.monitor_summary = monitor_summary;
        self.messages_recorded = messages_recorded;
        self
    }
}
