//! Threads for DepthColNet batches: a batch of frames cut into parts of
//! [`FRAMES_PER_TASK`] frames, taken by whichever worker of a persistent
//! rayon pool is free (work stealing), each worker with its own engine
//! [`Workspace`]. A split fixed in advance (one contiguous part per worker)
//! left a core idle whenever an env actor delayed one worker: the other
//! finished its part and waited. The engine gives every frame the same bits
//! whatever its part, and its work per frame does not depend on the batch
//! size (callgrind: 11.94 M instructions per frame of the fast model at
//! batch 4, 8, 16 and 32), so the split changes neither a result nor the
//! work.

use std::sync::Mutex;

use colonav::depth::engine::{DepthEngine, StageTimes, Workspace};

/// Frames per task of a batch (see the module docs).
pub const FRAMES_PER_TASK: usize = 1;

/// A pool of `threads` workers and their workspaces (one per worker,
/// indexed by the worker's pool index; a lock only a task of that worker
/// takes, so it is never contended).
pub struct DepthPool {
    pool: Option<rayon::ThreadPool>,
    workspaces: Vec<Mutex<Workspace>>,
}

impl DepthPool {
    /// `threads ≥ 1` workers (1: the calling thread alone, no pool).
    pub fn new(threads: usize) -> anyhow::Result<Self> {
        let threads = threads.max(1);
        let pool = if threads > 1 {
            Some(rayon::ThreadPoolBuilder::new().num_threads(threads).thread_name(|i| format!("depth-{i}")).build()?)
        } else {
            None
        };
        Ok(Self { pool, workspaces: (0..threads).map(|_| Mutex::new(Workspace::default())).collect() })
    }

    /// The stage times of the first worker's workspace.
    pub fn first_worker_times(&self) -> StageTimes {
        self.workspaces[0].lock().unwrap_or_else(|e| e.into_inner()).times
    }

    /// `engine.predict` of `frames` (`w × h` RGB8) into `out` (`[n, h, w]`),
    /// in parts of [`FRAMES_PER_TASK`] frames spread over the workers.
    pub fn predict(&mut self, engine: &DepthEngine, frames: &[&[u8]], w: usize, h: usize, out: &mut [f32]) {
        let n = frames.len();
        if n == 0 {
            return;
        }
        match &self.pool {
            Some(pool) if n > 1 => {
                let workspaces = &self.workspaces;
                pool.scope(|s| {
                    for (o, f) in out.chunks_mut(FRAMES_PER_TASK * w * h).zip(frames.chunks(FRAMES_PER_TASK)) {
                        s.spawn(move |_| {
                            // Tasks of a scope run on the pool's workers.
                            let i = rayon::current_thread_index().unwrap_or(0).min(workspaces.len() - 1);
                            let mut ws = workspaces[i].lock().unwrap_or_else(|e| e.into_inner());
                            engine.predict(f, w, h, o, &mut ws);
                        });
                    }
                });
            }
            _ => engine.predict(frames, w, h, out, self.workspaces[0].get_mut().unwrap_or_else(|e| e.into_inner())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use colonav::depth::engine::{EngineOptions, Precision};
    use colonav::depth::{DepthAnything, DepthModelConfig};

    /// Frames with a different gradient each, so a mixed-up order shows.
    fn frames(n: usize, w: usize, h: usize) -> Vec<Vec<u8>> {
        (0..n)
            .map(|k| (0..w * h * 3).map(|i| ((i * (k + 3) + 17 * k) % 251) as u8).collect())
            .collect()
    }

    /// However a batch is cut into tasks and however many workers take them,
    /// every frame's depth is the single-threaded engine's, bit for bit, in
    /// the frames' order (batch sizes below, at and above the task count).
    #[test]
    fn every_split_gives_the_single_threaded_depth_bit_for_bit() {
        let model = DepthAnything::init(&DepthModelConfig::tiny(), 5, &Device::flex()).unwrap();
        let (w, h) = (20, 16);
        for precision in [Precision::F32, Precision::Int16] {
            let engine = DepthEngine::new(&model, EngineOptions { precision, ..EngineOptions::default() }).unwrap();
            let all = frames(7, w, h);
            for n in [1, 2, 3, 7] {
                let refs: Vec<&[u8]> = all[..n].iter().map(|f| f.as_slice()).collect();
                let mut alone = vec![0.0f32; n * w * h];
                DepthPool::new(1).unwrap().predict(&engine, &refs, w, h, &mut alone);
                assert!(alone.iter().all(|v| v.is_finite()));
                if n > 1 {
                    // Distinct frames give distinct maps, so a mixed-up order would show.
                    assert_ne!(alone[..w * h], alone[w * h..2 * w * h]);
                }
                for threads in [2, 3] {
                    let mut pool = DepthPool::new(threads).unwrap();
                    for _ in 0..2 {
                        let mut split = vec![f32::NAN; n * w * h];
                        pool.predict(&engine, &refs, w, h, &mut split);
                        let same = alone.iter().zip(&split).all(|(a, b)| a.to_bits() == b.to_bits());
                        assert!(same, "{precision:?}, {n} frames on {threads} workers differ from one thread");
                    }
                }
            }
        }
    }
}
