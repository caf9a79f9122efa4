//! When a video takes its frames, so that it plays in real time whatever the control rate.
//!
//! A video at `fps` frames per second shows frame `i` at `i / fps` seconds; the simulation moves
//! in environment steps of `dt = timestep · frame_skip`. Frame `i` of an episode shows the state
//! of the last step at or before simulated time `i / fps`. When a step is longer than a frame
//! period (Pusher, Thrower and the double pendulum: dt = 0.05 s against 1/30 s), the step's
//! state is shown for as many frames as it lasts, instead of one frame per step, which played
//! those tasks 1.5× too fast. An episode of simulated time `T` so takes `1 + ⌊T·fps⌋` frames:
//! its video lasts between `T` and `T + 1/fps`.

/// The frame schedule of one video (see the module docs).
#[derive(Debug, Clone)]
pub struct FrameClock {
    fps: f64,
    /// Index (within the episode) of the next frame to show.
    next: u64,
}

impl FrameClock {
    /// A clock for `fps` frames per second of simulated time (positive and finite).
    pub fn new(fps: f64) -> FrameClock {
        FrameClock { fps, next: 0 }
    }

    /// The frames to show at the start of an episode (simulated time 0): one, its first state.
    pub fn start_episode(&mut self) -> usize {
        self.next = 1;
        1
    }

    /// How many frames show the state reached at simulated time `t` of the episode: one per
    /// frame time in (the previous step's time, `t`].
    pub fn frames_at(&mut self, t: f64) -> usize {
        // Frame times are computed from their index, so no error accumulates; the slack absorbs
        // the rounding of `steps · dt` (a step that ends on a frame time shows it).
        let slack = 1e-9 * t.abs().max(1.0);
        let mut n = 0;
        while self.next as f64 / self.fps <= t + slack {
            self.next += 1;
            n += 1;
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::tasks::TASKS;
    use crate::sim::model::Model;

    /// Frames of episodes of the given step counts, at `dt` per step and `fps`.
    fn frames(dt: f64, fps: f64, episodes: &[usize]) -> usize {
        let mut clock = FrameClock::new(fps);
        let mut n = 0;
        for &steps in episodes {
            n += clock.start_episode();
            for s in 1..=steps {
                n += clock.frames_at(s as f64 * dt);
            }
        }
        n
    }

    #[test]
    fn every_tasks_video_lasts_its_simulated_time_within_one_frame() {
        for task in &TASKS {
            let model = Model::load_from_str(task.model_file, task.model_xml).unwrap();
            let dt = model.physics_options().timestep * task.frame_skip as f64;
            for fps in [30.0, 24.0, 60.0, 10.0] {
                for steps in [1, 7, 50, task.max_episode_steps] {
                    let simulated = steps as f64 * dt;
                    let video = frames(dt, fps, &[steps]) as f64 / fps;
                    assert!(
                        video >= simulated - 1e-9 && video <= simulated + 1.0 / fps + 1e-9,
                        "{}: {steps} steps of {dt} s = {simulated} s, video {video} s at {fps} fps",
                        task.name
                    );
                }
            }
        }
    }

    #[test]
    fn a_step_longer_than_a_frame_is_shown_for_as_long_as_it_lasts() {
        // dt = 0.05 s at 30 fps: 20 steps (1 s) take 31 frames, not 21.
        assert_eq!(frames(0.05, 30.0, &[20]), 31);
        // dt = 0.008 s (Hopper) at 25 fps: 40 steps (0.32 s) take 1 + 8 frames.
        assert_eq!(frames(0.008, 25.0, &[40]), 9);
        // Each episode starts over at time 0 with its first state.
        assert_eq!(frames(0.05, 30.0, &[20, 20]), 62);
    }
}
