//! Every config under deployments/ is one Zenoh accepts, through the same path the binaries use.

use sarp_bus::ZenohArgs;
use std::path::{Path, PathBuf};

fn json5_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let p = entry.path();
        if p.is_dir() {
            json5_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "json5")
            // Deployment descriptions (`sarp launch`) sit beside the Zenoh configs.
            && !p.to_string_lossy().ends_with(".deploy.json5")
        {
            out.push(p);
        }
    }
}

#[test]
fn every_deployment_config_loads() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deployments");
    let mut files = Vec::new();
    json5_files(&root, &mut files);
    assert!(!files.is_empty(), "no configs under {}", root.display());
    for f in files {
        let args = ZenohArgs {
            config: Some(f.clone()),
            ..Default::default()
        };
        let config = args
            .to_config()
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let mode = config.get_json("mode").unwrap();
        assert!(
            ["\"router\"", "\"client\"", "\"peer\""].contains(&mode.as_str()),
            "{}: mode {mode}",
            f.display()
        );
        assert_eq!(
            config.get_json("scouting/multicast/enabled").unwrap(),
            "false",
            "{}",
            f.display()
        );
    }
}
