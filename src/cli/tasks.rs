//! `marvel tasks`: the MuJoCo tasks and their dimensions.

use crate::env::{find_task, TASKS};

/// List the MuJoCo tasks with their observation, action and verification-state dimensions.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Show one task in detail, with the meaning of each verification-state coordinate.
    pub task: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.task {
        None => {
            println!(
                "{:<16} {:<26} {:>4} {:>4} {:>6} {:>5} {:>7} {:>8}",
                "task", "gym task", "obs", "act", "verif", "skip", "dt [s]", "horizon"
            );
            for t in TASKS.iter() {
                let dt = timestep(t.model_xml) * t.frame_skip as f64;
                println!(
                    "{:<16} {:<26} {:>4} {:>4} {:>6} {:>5} {:>7} {:>8}",
                    t.name,
                    t.gym_id,
                    t.obs_dim,
                    t.act_dim,
                    t.verif_dim,
                    t.frame_skip,
                    dt,
                    t.max_episode_steps
                );
            }
        }
        Some(name) => {
            let t = find_task(&name)?;
            println!(
                "{} (models {}, file models/{})",
                t.name, t.gym_id, t.model_file
            );
            println!(
                "observation {}, action {}, frame skip {}, horizon {}",
                t.obs_dim, t.act_dim, t.frame_skip, t.max_episode_steps
            );
            println!(
                "verification state ({}, layout {}):",
                t.verif_dim,
                crate::benchmark::layout::StateLayout::of_task(t).id
            );
            for (i, c) in t.verif_coords.iter().enumerate() {
                println!("  {i:>2}  {c}");
            }
        }
    }
    Ok(())
}

/// The `timestep` attribute of the model's `<option>` (MuJoCo's default 0.002 otherwise);
/// read from the text so that listing tasks needs no model compilation.
fn timestep(xml: &str) -> f64 {
    xml.find("<option")
        .and_then(|i| {
            let rest = &xml[i..];
            let end = rest.find('>')?;
            let opt = &rest[..end];
            let j = opt.find("timestep=\"")? + "timestep=\"".len();
            opt[j..].split('"').next()?.parse().ok()
        })
        .unwrap_or(0.002)
}
