//! `poco import zarr` and `poco import rosbag2`: other tools' recordings to poco episode files.
//! Thin over poco-import.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use poco_import::rosbag2::{RosbagImportOptions, RosbagMapping, import_rosbag2};
use poco_import::zarr::{ZarrImportOptions, ZarrMapping, import_zarr};

/// Import data recorded by other tools into a poco episode file.
#[derive(Args, Debug)]
pub struct ImportArgs {
    #[command(subcommand)]
    source: ImportSource,
}

#[derive(Subcommand, Debug)]
enum ImportSource {
    /// A DP3 / Diffusion Policy replay buffer (zarr format 2: data/point_cloud, data/state,
    /// data/action, data/img, meta/episode_ends).
    Zarr(ZarrArgs),
    /// ROS 2 bags (MCAP storage, CDR messages), aligned to the control ticks by header stamp;
    /// prints the sync report.
    Rosbag2(RosbagArgs),
}

#[derive(Args, Debug)]
struct RosbagArgs {
    /// The bags: rosbag2 directories or .mcap files (with `split.mode = "bag"`, one episode
    /// each).
    #[arg(required = true)]
    bags: Vec<PathBuf>,
    /// Mapping of topics to poco fields (TOML; docs/data.md, "Rosbag2 mapping").
    #[arg(long, value_name = "FILE.toml")]
    mapping: PathBuf,
    /// Output poco episode file.
    #[arg(long, value_name = "FILE.mcap")]
    out: PathBuf,
    /// Replace --out if it exists.
    #[arg(long)]
    overwrite: bool,
    /// Print the sync report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct ZarrArgs {
    /// The zarr store (a directory).
    store: PathBuf,
    /// Mapping of arrays to poco fields (TOML; docs/data.md, "Zarr mapping").
    #[arg(long, value_name = "FILE.toml")]
    mapping: PathBuf,
    /// Output poco episode file.
    #[arg(long, value_name = "FILE.mcap")]
    out: PathBuf,
    /// Replace --out if it exists.
    #[arg(long)]
    overwrite: bool,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `poco import`.
pub fn run(args: ImportArgs) -> Result<()> {
    match args.source {
        ImportSource::Zarr(args) => run_zarr(args),
        ImportSource::Rosbag2(args) => run_rosbag2(args),
    }
}

fn run_rosbag2(args: RosbagArgs) -> Result<()> {
    let mapping = RosbagMapping::from_file(&args.mapping)?;
    let report = import_rosbag2(&RosbagImportOptions {
        bags: args.bags.clone(),
        mapping,
        out: args.out.clone(),
        overwrite: args.overwrite,
    })
    .with_context(|| format!("poco import rosbag2 --out {}", args.out.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}

fn run_zarr(args: ZarrArgs) -> Result<()> {
    let mapping = ZarrMapping::from_file(&args.mapping)?;
    let report = import_zarr(&ZarrImportOptions {
        store: args.store.clone(),
        mapping,
        out: args.out.clone(),
        overwrite: args.overwrite,
    })
    .with_context(|| format!("poco import zarr {}", args.store.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{}: {} episodes, {} steps from {}; {:.2} MB",
        report.out.display(),
        report.episodes,
        report.steps,
        args.store.display(),
        report.bytes as f64 / 1e6
    );
    for a in &report.arrays {
        println!(
            "  {:<22} {:<4} {:?} ({})",
            a.name, a.dtype, a.shape, a.compressor
        );
    }
    for note in &report.notes {
        println!("  note: {note}");
    }
    Ok(())
}
