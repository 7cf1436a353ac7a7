"""PyTorch side of the PPO update benchmark (`colonav bench CONFIG --only ppo`,
`cargo bench -p colonav --bench ppo`).

The network, loss and optimiser are those of `src/ppo/` (rl_games `a2c_continuous`
with the `actor_critic` network, `separate = false`, `d2rl = true`):

- trunk: x [m, 4] -> Linear(4, 128) -> ELU -> cat(z1, x) -> Linear(132, 64) -> ELU
  (rl_games' `D2RLNet`), fused head Linear(64, 3 + 1) = [mu | v], free log_std [3];
  initialised like `NetShape::init_params` (PyTorch `Linear` bound 1/sqrt(fan_in)
  uniform weights, zero biases, log_std 0);
- loss per minibatch: clipped surrogate (eps 0.2) + 0.5 * critic_coef (4) * clipped
  value loss - entropy_coef (0) * entropy + bounds_loss_coef (1e-4) * mean sum
  relu(|mu| - 1.1)^2 (`PpoConfig::default()`, which configs/quickstart.toml keeps);
- grad-norm clip 1.0, `torch.optim.Adam(lr, eps=1e-8)`, rl_games' adaptive lr from the
  analytic KL of the minibatch.

One timed iteration = one `PpoLearner::update` with `mini_epochs = 1` and
`minibatch = batch = 16 * n_envs` (what `benches/ppo.rs` and `colonav bench --only
ppo` time): running mean/std of the observations (float64) + normalise + clip, GAE
over [16, n_envs], explained variance, running mean/std of the returns + value
normalisation, a random permutation and the gather of the minibatch, advantage
normalisation, forward, loss, backward, clip, Adam, and the diagnostics (analytic KL,
approx KL, clip fraction, bounds loss) read back as Python floats — a gradient step
on exactly `minibatch` samples. The synthetic rollout (random observations in
[-1, 1], random rewards, periodic terminations / truncations, actions sampled from
the initial policy) is built once, outside the timing.

Timing: 3 warm-up iterations, then iterations until `--seconds` have passed; the
figure is `minibatch / median(iteration time)` samples/s (mean beside it).

Run: python experiments/perf/bench_ppo_torch.py --threads 2 [--seconds S] [--json OUT]
(`experiments/perf/run.sh` runs it back to back with `colonav bench --only ppo` and
summarises both). Needs only torch: run.sh's venv (`target/parity-venv`, CPU torch
from download.pytorch.org/whl/cpu, else PyPI's), or any `pip install torch`.
Prints a markdown table with the load average; `--json` writes the rows, the
commit and the load average at start and end.
"""
import argparse
import json
import math
import os
import statistics
import subprocess
import time

import torch
import torch.nn.functional as F

OBS, ACT, HORIZON = 4, 3, 16
HIDDEN = (128, 64)
LR, KL_TARGET, MIN_LR, MAX_LR = 3e-4, 0.008, 1e-6, 1e-2
GAMMA, LAMBDA, CLIP, CRITIC, BOUNDS, SOFT_BOUND, MAX_GRAD, OBS_CLIP = 0.99, 0.95, 0.2, 4.0, 1e-4, 1.1, 1.0, 5.0
ENTROPY = 0.0  # `ppo.entropy_coef` (the default; the term stays in the graph like rl_games')
MINIBATCHES = (1024, 4096, 16384, 65536)


class ActorCritic(torch.nn.Module):
    """rl_games `actor_critic` with d2rl, one trunk, fused [mu | v] head."""

    def __init__(self):
        super().__init__()
        self.l1 = torch.nn.Linear(OBS, HIDDEN[0])
        self.l2 = torch.nn.Linear(HIDDEN[0] + OBS, HIDDEN[1])
        self.head = torch.nn.Linear(HIDDEN[1], ACT + 1)
        self.log_std = torch.nn.Parameter(torch.zeros(ACT))
        for lin in (self.l1, self.l2, self.head):
            torch.nn.init.zeros_(lin.bias)  # rl_games' `default` initialiser: zero biases

    def forward(self, x):
        z = F.elu(self.l1(x))
        z = F.elu(self.l2(torch.cat([z, x], dim=1)))
        return self.head(z)


class RunningMeanStd:
    """`src/ppo/normalizer.rs` (float64, population variance, Chan's merge)."""

    def __init__(self, dim):
        self.mean = torch.zeros(dim, dtype=torch.float64)
        self.var = torch.ones(dim, dtype=torch.float64)
        self.count = 1e-4

    def update(self, x):
        x = x.double()
        b_mean, b_var, n = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        tot = self.count + n
        delta = b_mean - self.mean
        self.var = (self.var * self.count + b_var * n + delta * delta * self.count * n / tot) / tot
        self.mean = self.mean + delta * n / tot
        self.count = tot

    def normalize(self, x):
        return ((x.double() - self.mean) / torch.sqrt(self.var + 1e-5)).float()


def gae(rewards, values, terminated, truncated, boot, last_values):
    """`src/ppo/gae.rs` on [T, n] tensors (bootstrap_truncated = true)."""
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(last_values)
    for t in reversed(range(rewards.shape[0])):
        nxt = last_values if t + 1 == rewards.shape[0] else values[t + 1]
        stop = terminated[t] | truncated[t]
        nxt = torch.where(truncated[t], boot[t], nxt)
        nxt = torch.where(terminated[t], torch.zeros_like(nxt), nxt)
        delta = rewards[t] + GAMMA * nxt - values[t]
        last = delta + GAMMA * LAMBDA * torch.where(stop, torch.zeros_like(last), last)
        adv[t] = last
    return adv, adv + values


def rollout(model, n_envs, gen):
    """Synthetic rollout like `colonav::ppo::synthetic_rollout` (same recipe, other numbers)."""
    t_idx = torch.arange(HORIZON).view(-1, 1)
    e_idx = torch.arange(n_envs).view(1, -1)
    obs = torch.rand(HORIZON, n_envs, OBS, generator=gen) * 2 - 1
    with torch.no_grad():
        y = model(obs.view(-1, OBS)).view(HORIZON, n_envs, ACT + 1)
    mus, values = y[..., :ACT], y[..., ACT]
    std = model.log_std.detach().exp()
    actions = mus + std * torch.randn(HORIZON, n_envs, ACT, generator=gen)
    z = (actions - mus) / std
    logp = (-0.5 * z * z - model.log_std.detach() - 0.5 * math.log(2 * math.pi)).sum(-1)
    return dict(
        obs=obs.reshape(-1, OBS), actions=actions.reshape(-1, ACT), mus=mus.reshape(-1, ACT),
        log_stds=model.log_std.detach().expand(HORIZON * n_envs, ACT).clone(), log_probs=logp.reshape(-1),
        values=values, rewards=torch.rand(HORIZON, n_envs, generator=gen) * 2 - 1,
        terminated=(e_idx + t_idx) % 97 == 0, truncated=(e_idx + t_idx) % 61 == 0,
        boot=values.clone(), last_values=torch.zeros(n_envs),
    )


class Learner:
    def __init__(self, n_envs):
        self.model = ActorCritic()
        self.opt = torch.optim.Adam(self.model.parameters(), lr=LR, eps=1e-8)
        self.obs_rms, self.value_rms = RunningMeanStd(OBS), RunningMeanStd(1)
        self.lr = LR
        self.n_envs = n_envs

    def update(self, buf):
        """One PPO update with mini_epochs = 1, minibatch = batch (module docs)."""
        model = self.model
        # 1. Observation normalisation.
        self.obs_rms.update(buf["obs"])
        b_obs = self.obs_rms.normalize(buf["obs"]).clamp(-OBS_CLIP, OBS_CLIP)
        # 2. GAE; explained variance.
        adv, ret = gae(buf["rewards"], buf["values"], buf["terminated"], buf["truncated"], buf["boot"],
                       buf["last_values"])
        adv, ret, values = adv.reshape(-1), ret.reshape(-1), buf["values"].reshape(-1)
        ev = 1 - (ret.double() - values.double()).var(unbiased=False) / ret.double().var(unbiased=False)
        # 3. Value normalisation.
        self.value_rms.update(ret.view(-1, 1))
        ret_n = self.value_rms.normalize(ret.view(-1, 1)).view(-1)
        val_n = self.value_rms.normalize(values.view(-1, 1)).view(-1)
        # 4. One minibatch = the whole shuffled batch.
        idx = torch.randperm(b_obs.shape[0])
        x, act, oldlp = b_obs[idx], buf["actions"][idx], buf["log_probs"][idx]
        r_n, v_n, old_mu, old_ls = ret_n[idx], val_n[idx], buf["mus"][idx], buf["log_stds"][idx]
        a = adv[idx].double()
        a = ((a - a.mean()) / (a.std(unbiased=False) + 1e-8)).float()

        y = model(x)
        mu, v = y[:, :ACT], y[:, ACT]
        log_std = model.log_std
        z = (act - mu) * torch.exp(-log_std)
        newlp = -0.5 * (z * z).sum(1) - log_std.sum() - ACT * 0.5 * math.log(2 * math.pi)
        logratio = newlp - oldlp
        ratio = logratio.exp()
        pg_loss = torch.max(-a * ratio, -a * ratio.clamp(1 - CLIP, 1 + CLIP)).mean()
        v_clipped = v_n + (v - v_n).clamp(-CLIP, CLIP)
        v_loss = torch.max((v - r_n) ** 2, (v_clipped - r_n) ** 2).mean()
        b_loss = ((mu.abs() - SOFT_BOUND).clamp_min(0) ** 2).sum(1).mean()
        entropy = (log_std + 0.5 + 0.5 * math.log(2 * math.pi)).sum()
        loss = pg_loss + 0.5 * CRITIC * v_loss - ENTROPY * entropy + BOUNDS * b_loss
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), MAX_GRAD)
        for g in self.opt.param_groups:
            g["lr"] = self.lr
        self.opt.step()
        with torch.no_grad():
            # Analytic KL(pi_new || pi_old) (rl_games `policy_kl`), approx KL, clip fraction.
            ls0, ls1 = log_std.detach(), old_ls
            kl = (ls1 - ls0 + (torch.exp(2 * ls0) + (mu.detach() - old_mu) ** 2) / (2 * torch.exp(2 * ls1)) - 0.5)
            kl = kl.sum(1).mean().item()
            approx_kl = ((ratio - 1) - logratio).mean().item()
            clip_frac = ((ratio - 1).abs() > CLIP).float().mean().item()
        if kl > 2 * KL_TARGET:
            self.lr = max(self.lr / 1.5, MIN_LR)
        elif kl < 0.5 * KL_TARGET:
            self.lr = min(self.lr * 1.5, MAX_LR)
        return dict(pg_loss=pg_loss.item(), v_loss=v_loss.item(), b_loss=b_loss.item(), kl=kl, approx_kl=approx_kl,
                    clip_frac=clip_frac, grad_norm=float(grad_norm), ev=float(ev))


def commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except Exception:
        return "unknown"


def load_average():
    try:
        return " ".join(open("/proc/loadavg").read().split()[:3])
    except OSError:
        return "?"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (set OMP/MKL_NUM_THREADS alike)")
    ap.add_argument("--seconds", type=float, default=3.0, help="measurement time per minibatch size")
    ap.add_argument("--minibatch", type=int, nargs="*", default=list(MINIBATCHES))
    ap.add_argument("--json", help="write the rows as JSON here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass
    torch.manual_seed(0)
    start_load = load_average()
    print(f"load average: {start_load}  torch {torch.__version__}  threads {torch.get_num_threads()}")
    print()
    print("| bench | rows | threads | samples/s (median) | samples/s (mean) | iterations | load avg 1/5/15 |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for mb in args.minibatch:
        learner = Learner(mb // HORIZON)
        buf = rollout(learner.model, mb // HORIZON, torch.Generator().manual_seed(1))
        for _ in range(3):
            learner.update(buf)
        times, t_end = [], time.perf_counter() + args.seconds
        while time.perf_counter() < t_end or len(times) < 5:
            t0 = time.perf_counter()
            learner.update(buf)
            times.append(time.perf_counter() - t0)
        med, mean = statistics.median(times), statistics.fmean(times)
        load = load_average()
        row = dict(side="pytorch", bench="ppo_update", minibatch=mb, threads=torch.get_num_threads(),
                   samples_per_s=mb / med, samples_per_s_mean=mb / mean, iterations=len(times),
                   median_s=med, load_average=load)
        rows.append(row)
        print(f"| ppo_update | {mb} | {row['threads']} | {mb / med:.0f} | {mb / mean:.0f} | {len(times)} | "
              f"{load.replace(' ', ' / ')} |", flush=True)
    print()
    print(f"load average: {load_average()}")
    if args.json:
        tmp = args.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump({"commit": commit(), "load_average_start": start_load, "load_average_end": load_average(),
                       "threads": args.threads, "torch": torch.__version__,
                       "network": {"obs_dim": OBS, "act_dim": ACT, "hidden": list(HIDDEN), "d2rl": True,
                                   "activation": "elu"},
                       "rows": rows}, f, indent=1)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
