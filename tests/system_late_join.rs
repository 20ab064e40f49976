//! A late-joining inference service catches up by snapshot and answers the same lambda as one
//! that followed every delta from the start.

use nalgebra::{Isometry3, Point3};
use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_context::SceneGraphDataset;
use sarp_tests::unique_fleet;
use sarp_wire::{
    Detection, GraphDelta, LikelihoodReply, LikelihoodRequest, LocalSceneGraph, Relation,
};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

fn dataset() -> SceneGraphDataset {
    let mut d = SceneGraphDataset::new();
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    for i in 0..40 {
        let labels = match i % 4 {
            0 => s(&["Apple", "Fridge", "CounterTop"]),
            1 => s(&["Apple", "CounterTop"]),
            2 => s(&["Bowl", "Sink"]),
            _ => s(&["Fridge", "Sink"]),
        };
        d.push_image(&labels, &[]).unwrap();
    }
    d
}

fn local(robot: &str, seq: u64, x: f64, labels: &[&str]) -> LocalSceneGraph {
    LocalSceneGraph {
        robot_id: robot.into(),
        seq,
        stamp_ns: 0,
        pose: Isometry3::translation(x, 1.5, 0.0),
        detections: labels
            .iter()
            .enumerate()
            .map(|(k, l)| Detection {
                label: (*l).into(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: Point3::new(0.3 * k as f64, -1.0, 0.2),
            })
            .collect(),
        relations: vec![Relation {
            subject: 0,
            predicate: "near".into(),
            object: 1,
            score: 0.8,
        }],
    }
}

async fn open(fleet: &str, listen: Vec<String>, connect: Vec<String>, name: &str) -> Bus {
    Bus::open(&ZenohArgs::loopback_peer(fleet, listen, connect), name)
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn late_inference_answers_like_the_early_one() {
    let fleet = unique_fleet("late");
    let ep = loopback_endpoint(free_port().unwrap());
    let (trigger, shutdown) = Shutdown::new();
    let data = Arc::new(sarp_context::ContextData::Views(dataset()));
    let client = open(&fleet, vec![ep.clone()], vec![], "client").await;
    let keys = client.keys().clone();
    let fusion_ctx = ServiceContext::new(
        open(&fleet, vec![], vec![ep.clone()], "fusion").await,
        "graph-fusion",
        "0",
        shutdown.clone(),
    );
    let fusion = tokio::spawn(graph_fusion::run(
        fusion_ctx,
        graph_fusion::FusionSettings::default(),
    ));
    let early_ctx = ServiceContext::new(
        open(&fleet, vec![], vec![ep.clone()], "inference.early").await,
        "inference",
        "early",
        shutdown.clone(),
    );
    let early = tokio::spawn(inference::run(
        early_ctx,
        data.clone(),
        inference::InferenceSettings::default(),
    ));
    let deltas = client
        .subscribe::<GraphDelta>(&keys.graph_delta())
        .await
        .unwrap();
    let replies = client
        .subscribe::<LikelihoodReply>(&keys.likelihood_replies())
        .await
        .unwrap();
    // Both services up: their tokens follow their subscriptions and queryables.
    client
        .wait_alive(
            &[
                keys.service_alive("graph-fusion", "0"),
                keys.service_alive("inference", "early"),
            ],
            Duration::from_secs(10),
        )
        .await
        .expect("services come up");
    let graphs = [
        local("r1", 0, 0.0, &["Apple", "CounterTop"]),
        local("r2", 0, 3.0, &["Fridge", "Sink"]),
        local("r1", 1, 6.0, &["Bowl", "Sink"]),
    ];
    for g in &graphs {
        client
            .put(&keys.local_graph(&g.robot_id), g.clone())
            .await
            .unwrap();
    }
    let mut version = 0;
    for _ in &graphs {
        let d = tokio::time::timeout(Duration::from_secs(5), deltas.recv())
            .await
            .expect("delta")
            .unwrap()
            .unwrap();
        version = version.max(d.envelope.body.version);
    }
    assert!(version > 0);
    // Now the late one joins: only the snapshot can give it the graph.
    let late_ctx = ServiceContext::new(
        open(&fleet, vec![], vec![ep.clone()], "inference.late").await,
        "inference",
        "late",
        shutdown.clone(),
    );
    let late = tokio::spawn(inference::run(
        late_ctx,
        data.clone(),
        inference::InferenceSettings::default(),
    ));
    client
        .wait_alive(
            &[keys.service_alive("inference", "late")],
            Duration::from_secs(10),
        )
        .await
        .expect("the late service comes up");
    let req = LikelihoodRequest {
        kind: sarp_wire::LikelihoodKind::Bias,
        task_id: "t1".into(),
        request_id: 7,
        target: "Apple".into(),
        min_graph_version: version,
        waypoints: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(3.0, 0.0, 0.0),
            Point3::new(6.0, 0.0, 0.0),
        ],
        radius_m: 1.5,
        images: vec![],
        images_wait_ms: 0,
    };
    client
        .put(&keys.likelihood_requests(), req.clone())
        .await
        .unwrap();
    let mut answers: BTreeMap<String, LikelihoodReply> = BTreeMap::new();
    while answers.len() < 2 {
        let r = tokio::time::timeout(Duration::from_secs(10), replies.recv())
            .await
            .expect("reply")
            .unwrap()
            .unwrap();
        answers.insert(r.envelope.sender.clone(), r.envelope.body);
    }
    let e = &answers["inference.early"];
    let l = &answers["inference.late"];
    assert_eq!(e.graph_version, version);
    assert_eq!(
        l.graph_version, version,
        "the late service did not get the graph by snapshot"
    );
    assert_eq!(e.lambda, l.lambda);
    assert_eq!(e.lambda.len(), 3);
    // The context must tell locations apart (Apple co-occurs with CounterTop, not with Sink).
    assert!(e.lambda[0] > e.lambda[2], "{:?}", e.lambda);
    // The context prior of the same graph (what a new task in this building starts from):
    // `sarp_context::context_prior` over the labels at each waypoint, from both services.
    let prior_req = LikelihoodRequest {
        kind: sarp_wire::LikelihoodKind::Prior,
        task_id: "t2".into(),
        request_id: 8,
        ..req.clone()
    };
    client
        .put(&keys.likelihood_requests(), prior_req.clone())
        .await
        .unwrap();
    let mut priors: BTreeMap<String, LikelihoodReply> = BTreeMap::new();
    while priors.len() < 2 {
        let r = tokio::time::timeout(Duration::from_secs(10), replies.recv())
            .await
            .expect("reply")
            .unwrap()
            .unwrap();
        if r.envelope.body.request_id == 8 {
            priors.insert(r.envelope.sender.clone(), r.envelope.body);
        }
    }
    let (pe, pl) = (&priors["inference.early"], &priors["inference.late"]);
    assert_eq!(pe.lambda, pl.lambda);
    assert!(
        pe.lambda.iter().all(|p| (0.0..=1.0).contains(p)),
        "{:?}",
        pe.lambda
    );
    assert!(pe.lambda[0] > pe.lambda[2], "prior {:?}", pe.lambda);
    assert_ne!(pe.lambda, e.lambda, "the prior is not the bias");
    trigger.trigger();
    for h in [early, late] {
        tokio::time::timeout(Duration::from_secs(5), h)
            .await
            .unwrap()
            .unwrap()
            .unwrap();
    }
    tokio::time::timeout(Duration::from_secs(5), fusion)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    client.close().await;
}
