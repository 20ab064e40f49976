//! The fleet monitor: who is alive (robots and services, by Zenoh liveliness, with history),
//! task progress, message rates per key, observation-to-command latency, and lost and
//! duplicated messages per sender (envelope sequence numbers). It publishes a JSON summary on
//! `sarp/<fleet>/fleet/summary` every period, and prints a one-line human status whenever that
//! line changes ([`FleetState::status_line`]; the JSON summaries instead with `json`), so that
//! `sarp launch`'s terminal is not flooded.
//!
//! The decisions are a sans-I/O core's ([`core::MonitorCore`]): it owns the [`FleetState`]
//! (the bookkeeping, bounded) and takes each liveliness change, sample and summary tick with
//! the time, and says what to print, what to publish, which scene's map the dashboard needs,
//! what to count; it reads no clock. This file is its adapter ([`run_with_views`]): it
//! subscribes to every liveliness token and every key of the fleet, hands each to the core
//! (stamped with the wall clock) and to the Foxglove live view, sleeps until the core's next
//! summary, carries out what the core returns, and at the shutdown takes what already arrived
//! before returning the last summary. The dashboard ([`http`]) and the live view
//! ([`foxglove_ws`]) are servers of their own, fed over channels the monitor never waits on.

pub mod core;
mod fleet;
pub mod foxglove_ws;
pub mod http;
mod settings;

pub use fleet::{
    FleetState, RobotView, DEPARTED_KEPT, ENDED_TASKS_KEPT, HISTORY_WINDOW, LATENCY_BUCKETS_MS,
    LATENCY_WINDOW, ROBOTS_KEPT, STATUSES_KEPT, TASKS_KEPT, TOKENS_KEPT,
};
pub use settings::MonitorSettings;

use crate::core::{CoreOptions, MonitorCore, Output};
use sarp_bus::bus::{LivelinessChange, LivelinessSubscriber, RawSample, RawSubscriber, ZEncoding};
use sarp_bus::core::Clock;
use sarp_bus::service::ServiceContext;
use sarp_bus::{now_ns, BusError};
use sarp_mcap::foxglove::MapSource;
use std::sync::atomic::Ordering;
use tokio::sync::watch;

/// Runs the monitor until the shutdown fires; returns the last summary.
pub async fn run(
    ctx: ServiceContext,
    settings: MonitorSettings,
) -> Result<serde_json::Value, BusError> {
    run_with_dashboard(ctx, settings, None).await
}

/// [`run`], serving the dashboard ([`http`]) on `dashboard` too. The monitor hands each
/// summary to the server and never waits for it.
pub async fn run_with_dashboard(
    ctx: ServiceContext,
    settings: MonitorSettings,
    dashboard: Option<tokio::net::TcpListener>,
) -> Result<serde_json::Value, BusError> {
    let views = Views {
        dashboard,
        ..Default::default()
    };
    run_with_views(ctx, settings, views).await
}

/// What the monitor serves besides the bus.
#[derive(Default)]
pub struct Views {
    /// The dashboard ([`http`]).
    pub dashboard: Option<tokio::net::TcpListener>,
    /// The Foxglove live view ([`foxglove_ws`]).
    pub foxglove_ws: Option<(tokio::net::TcpListener, foxglove_ws::LiveOptions)>,
    /// Where the dashboard's map (`/api/map`) of each assigned task's scene comes from
    /// (`recorder::foxglove::map_source`); `None`: no map.
    pub maps: Option<MapSource>,
}

/// [`run`], serving the dashboard and the Foxglove live view if given. The monitor hands
/// each message to them and never waits for them.
pub async fn run_with_views(
    ctx: ServiceContext,
    settings: MonitorSettings,
    views: Views,
) -> Result<serde_json::Value, BusError> {
    let (summaries, watched) = watch::channel(FleetState::default().summary(0.0));
    let (maps_drawn, map_rx) = watch::channel(serde_json::Value::Null);
    let server = views
        .dashboard
        .map(|l| tokio::spawn(http::serve_with_map(l, watched, map_rx)));
    let live = views.foxglove_ws.and_then(start_live_view);
    let keys = ctx.bus.keys().clone();
    let alive = ctx
        .bus
        .subscribe_liveliness(&keys.alive_all(), true)
        .await?;
    let all = ctx.bus.subscribe_raw(&keys.all()).await?;
    let presence = ctx.announce().await?;
    let options = CoreOptions::of(&settings, keys.fleet_summary(), views.maps.is_some());
    let mut monitor = Monitor {
        ctx: &ctx,
        core: MonitorCore::new(options),
        clock: Clock::start(),
        summaries,
        maps_drawn,
        maps: views.maps,
        live,
    };
    monitor.serve(&alive, &all).await;
    monitor.drain(&alive, &all).await;
    presence.close().await;
    if let Some(server) = server {
        server.abort();
    }
    monitor.stop_live_view().await;
    Ok(monitor.core.summary(monitor.clock.now()))
}

/// The live view, or none (said in the log) when it cannot start.
fn start_live_view(
    (listener, options): (tokio::net::TcpListener, foxglove_ws::LiveOptions),
) -> Option<foxglove_ws::LiveView> {
    foxglove_ws::LiveView::start(listener, options)
        .map_err(|e| tracing::error!(error = %e, "cannot start the Foxglove live view"))
        .ok()
}

/// The bus, terminal and servers side of a [`MonitorCore`].
struct Monitor<'a> {
    ctx: &'a ServiceContext,
    core: MonitorCore,
    clock: Clock,
    /// The dashboard's summary (only the latest is kept).
    summaries: watch::Sender<serde_json::Value>,
    /// The dashboard's map.
    maps_drawn: watch::Sender<serde_json::Value>,
    maps: Option<MapSource>,
    live: Option<foxglove_ws::LiveView>,
}

impl Monitor<'_> {
    /// Hands the core every change, sample and tick until the shutdown fires or a
    /// subscription ends.
    async fn serve(&mut self, alive: &LivelinessSubscriber, all: &RawSubscriber) {
        let (ctx, clock) = (self.ctx, self.clock);
        loop {
            let deadline = self.core.next_deadline();
            tokio::select! {
                change = alive.recv() => {
                    let Ok(change) = change else { break };
                    self.liveliness(change);
                }
                s = all.recv() => {
                    let Ok(s) = s else { break };
                    self.sample(s).await;
                }
                _ = clock.sleep_until(deadline) => self.tick().await,
                _ = ctx.shutdown.wait() => break,
            }
        }
    }

    /// What arrived before the shutdown still counts (`sarp search` stops the monitor once it
    /// has everyone's last message), and the live view gets it too (the task's end is often
    /// among it); the dashboard, stopping, draws no more maps.
    async fn drain(&mut self, alive: &LivelinessSubscriber, all: &RawSubscriber) {
        self.maps = None;
        while let Some(change) = alive.try_recv() {
            self.liveliness(change);
        }
        while let Some(s) = all.try_recv() {
            self.sample(s).await;
        }
    }

    fn liveliness(&mut self, change: LivelinessChange) {
        let (key, now) = (&change.key, self.clock.now());
        self.core.on_liveliness(now, key, change.alive, now_ns());
        if let Some(v) = &self.live {
            v.feed().liveliness(&change.key, change.alive);
        }
    }

    async fn sample(&mut self, s: RawSample) {
        if !self.core.takes(&s.key) {
            return;
        }
        self.ctx.counters.received_raw();
        let out = self.core.on_sample(self.clock.now(), &s.key, &s.payload);
        self.apply(out).await;
        if let Some(v) = &self.live {
            v.feed().sample(&s.key, s.encoding.to_string(), s.payload);
        }
    }

    /// The summary's time: the live view's figures go into the status, then the core's
    /// outputs out.
    async fn tick(&mut self) {
        if let Some(v) = &self.live {
            for (name, value) in v.counters().figures() {
                self.ctx.counters.set_extra(name, value as f64);
            }
        }
        let out = self.core.on_timer(self.clock.now());
        self.apply(out).await;
    }

    /// Carries out the core's outputs in order.
    async fn apply(&mut self, outputs: Vec<Output>) {
        for output in outputs {
            match output {
                Output::Print(line) => println!("{line}"),
                Output::Summary(summary) => self.publish(summary).await,
                Output::Map(scene) => self.draw(&scene),
                Output::Note(note) => note.record(&self.ctx.counters),
            }
        }
    }

    /// The summary to the dashboard and on the bus.
    async fn publish(&mut self, summary: serde_json::Value) {
        let bytes = summary.to_string().into_bytes();
        self.summaries.send_replace(summary);
        let key = self.ctx.bus.keys().fleet_summary();
        let put = self
            .ctx
            .bus
            .put_raw(&key, bytes, ZEncoding::APPLICATION_JSON);
        if put.await.is_ok() {
            self.ctx.counters.published();
        }
    }

    /// The map of a task's scene for the dashboard; a scene without one is said in the log.
    fn draw(&mut self, scene: &str) {
        let Some(maps) = self.maps.as_mut() else {
            return;
        };
        match maps(scene) {
            Ok(g) => {
                self.maps_drawn.send_replace(http::map_json(scene, &g));
            }
            Err(e) => tracing::warn!(scene, error = %e, "no map for the dashboard"),
        }
    }

    async fn stop_live_view(&mut self) {
        if let Some(v) = self.live.take() {
            let dropped = v.counters().dropped.load(Ordering::Relaxed);
            v.stop().await;
            tracing::info!(dropped, "Foxglove live view stopped");
        }
    }
}
