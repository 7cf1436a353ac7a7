//! Threads for DepthColNet batches: a batch of frames split into one
//! contiguous part per thread of a persistent rayon pool, each thread with
//! its own engine [`Workspace`]. The engine gives every frame the same bits
//! whatever its part, so the split never changes a result.

use colonav::depth::engine::{DepthEngine, Workspace};

/// A pool of `threads` workers and their workspaces.
pub struct DepthPool {
    pool: Option<rayon::ThreadPool>,
    workspaces: Vec<Workspace>,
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
        Ok(Self { pool, workspaces: (0..threads).map(|_| Workspace::default()).collect() })
    }

    /// The workspaces (their stage times).
    pub fn workspaces(&self) -> &[Workspace] {
        &self.workspaces
    }

    /// `engine.predict` of `frames` (`w × h` RGB8) into `out` (`[n, h, w]`),
    /// the frames split evenly over the workers.
    pub fn predict(&mut self, engine: &DepthEngine, frames: &[&[u8]], w: usize, h: usize, out: &mut [f32]) {
        let n = frames.len();
        if n == 0 {
            return;
        }
        let parts = self.workspaces.len().min(n);
        let per = n.div_ceil(parts);
        match &self.pool {
            Some(pool) if parts > 1 => pool.scope(|s| {
                for ((o, f), ws) in out.chunks_mut(per * w * h).zip(frames.chunks(per)).zip(self.workspaces.iter_mut()) {
                    s.spawn(move |_| engine.predict(f, w, h, o, ws));
                }
            }),
            _ => engine.predict(frames, w, h, out, &mut self.workspaces[0]),
        }
    }
}
