"""Training loop: AdamW + cosine schedule with warm-up, EMA, validation, checkpoints, resume, DDP.

Randomness is a pure function of (seed, step): the sample order comes from a
``DistributedSampler`` seeded per epoch, and the diffusion noise / steps / crop corners are
drawn for the whole global batch from a generator seeded with (seed, step), each rank taking
its rows. Hence a run with W processes and global batch B follows the same trajectory as one
process with batch B (up to floating-point summation order), and a resumed run continues
exactly where the checkpoint left off, provided it runs on as many torch CPU threads: the
thread count changes the summation order of the CPU kernels, so runs on 1 and on 2 threads part in
the last bits within a few steps. The history records the count of every run (``threads``: rows of
[first step, threads]).
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from diffusers.optimization import get_scheduler
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data.distributed import DistributedSampler
from tqdm.auto import tqdm

from scp_wbc.config import ConfigError
from scp_wbc.data.replay_buffer import ReplayBuffer
from scp_wbc.policy.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from scp_wbc.policy.config import PolicyConfig, config_diff
from scp_wbc.policy.dataset import SequenceDataset, ShapeMeta, split_episodes
from scp_wbc.policy.diffusion import DiffusionPolicy, rotvec_to_matrix, tilt_rot6d
from scp_wbc.policy.ema import EMA

log = logging.getLogger(__name__)

#: Config keys that may change when resuming.
RESUMABLE_KEYS = ("train.steps", "train.val_every", "train.ckpt_every", "train.val_batches")
#: Keys a fine-tune (``init_from``) may change besides RESUMABLE_KEYS: optimisation and augmentation only.
FINE_TUNE_KEYS = RESUMABLE_KEYS + ("train.lr", "train.proprio_noise", "train.tilt_noise_deg")


@dataclass
class TrainResult:
    """Outcome of :func:`train` (on rank 0; other ranks get the same losses)."""

    checkpoint: Path
    steps: int
    losses: list[float] = field(default_factory=list)
    val_losses: list[tuple[int, float]] = field(default_factory=list)
    steps_per_s: float = 0.0
    open_loop: dict[str, float] = field(default_factory=dict)
    plot: Path | None = None


def _dist_info() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def init_distributed_from_env() -> bool:
    """Initialise torch.distributed when launched by torchrun (WORLD_SIZE > 1); True if distributed."""
    if dist.is_initialized():
        return True
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return False
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    dist.init_process_group(backend)
    return True


def _device(rank: int) -> torch.device:
    if torch.cuda.is_available():
        local = int(os.environ.get("LOCAL_RANK", rank)) % torch.cuda.device_count()
        torch.cuda.set_device(local)
        return torch.device("cuda", local)
    return torch.device("cpu")


def train(data: str | Path, cfg: PolicyConfig, out: str | Path, *, seed: int = 0, resume: bool = False,
          device: str | torch.device | None = None, progress: bool = True,
          stop_at: int | None = None, init_from: str | Path | None = None) -> TrainResult:
    """Train a diffusion policy on the replay buffer at ``data`` and write the checkpoint ``out``.

    Also writes ``out`` + ``.loss.png`` (loss curves) and ``out`` + ``.log.json`` (history, open-loop
    validation errors). Works in a single process or under torch.distributed (one process per device).
    ``stop_at`` ends this run after that many total steps (checkpoint saved, resumable); the
    schedule still spans ``cfg.train.steps``.

    ``init_from`` fine-tunes: a new run (step 0, fresh optimiser and schedule) whose weights, normaliser
    included, and EMA start from that checkpoint's deployed weights; it may have been trained on other
    demonstrations, but its config (bar ``RESUMABLE_KEYS`` and ``train.lr``) and observation / action shapes
    must match. Ignored when ``resume`` finds ``out``: that run continues instead.

    Raises:
        ConfigError: bad data / config; CheckpointError: incompatible checkpoint on resume or init.
    """
    out = Path(out)
    rank, world = _dist_info()
    tc = cfg.train
    if tc.batch_size % world:
        raise ConfigError(f"train.batch_size {tc.batch_size} must be divisible by the number of processes {world}")
    dev = torch.device(device) if device is not None else _device(rank)
    rb = ReplayBuffer.open(data, "r")
    train_eps, val_eps = split_episodes(rb.n_episodes, tc.val_fraction, seed)
    ds = SequenceDataset(rb, cfg, train_eps)
    val_ds = SequenceDataset(rb, cfg, val_eps) if val_eps else None
    fingerprint = rb.fingerprint()
    # the camera placement of the training images (``camera_<key>`` attrs of the demonstrations;
    # missing in datasets from before it was recorded), checked against the task at run time
    cameras = {k: float(rb.attrs[f"camera_{k}"]) for k in ("fovy_deg", "framing") if f"camera_{k}" in rb.attrs}
    local_bs = tc.batch_size // world
    if len(ds) < tc.batch_size:
        raise ConfigError(f"{data}: {len(ds)} training samples, fewer than batch_size {tc.batch_size}")

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        policy = DiffusionPolicy(cfg, ds.shape_meta)
    policy.normalizer.fit(ds.normalizer_data(),
                          min_range={"proprio": ds.shape_meta.proprio_columns(cfg.encoder.proprio_min_range)})
    policy.to(dev)
    opt = torch.optim.AdamW(policy.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    sched = get_scheduler(tc.lr_schedule, opt, num_warmup_steps=tc.warmup_steps, num_training_steps=tc.steps)
    ema = EMA(policy, power=tc.ema_power, max_decay=tc.ema_max_decay, update_after_step=tc.ema_update_after_step)
    start = 0
    history: dict = {"loss": [], "val": [], "seed": seed}
    if resume and out.exists():
        ck = load_checkpoint(out, map_location=dev)
        _check_config(out, cfg, ck.config, RESUMABLE_KEYS, "resume")
        if ck.dataset_fingerprint != fingerprint:
            raise CheckpointError(f"{out}: cannot resume: checkpoint was trained on another dataset "
                                  f"(fingerprint {ck.dataset_fingerprint[:12]} != {fingerprint[:12]})")
        if ck.seed != seed:
            raise CheckpointError(f"{out}: cannot resume: checkpoint seed {ck.seed} != --seed {seed}")
        if ck.step > tc.steps:
            # nothing would run, and the save would stamp the checkpoint with the shorter schedule and step
            raise CheckpointError(f"{out}: cannot resume: checkpoint is at step {ck.step}, past train.steps "
                                  f"{tc.steps}; resume with --steps {ck.step} or more")
        policy.load_state_dict(ck.policy.state_dict())
        if ck.ema_policy is not None:
            ema.model.load_state_dict(ck.ema_policy.state_dict())
        ema.model.to(dev)
        ema.step_count = ck.ema_step_count
        if ck.optimizer is not None:
            opt.load_state_dict(ck.optimizer)
        if ck.lr_scheduler is not None:
            sched.load_state_dict(ck.lr_scheduler)
            # the schedule length may have changed (train.steps): use this run's lr at the resumed step
            for g, base, lam in zip(opt.param_groups, sched.base_lrs, sched.lr_lambdas):
                g["lr"] = base * lam(sched.last_epoch)
        start = ck.step
        history = ck.extra.get("history", history)
    elif init_from is not None:
        history["init_from"] = _init_weights(Path(init_from), cfg, policy, ema, ds.shape_meta, dev)
    threads = torch.get_num_threads()
    earlier = {int(n) for _, n in history.get("threads", [])}
    if earlier and earlier != {threads}:
        log.warning("%s: resumed on %d torch threads, earlier steps ran on %s: the weights will differ in their "
                    "last bits from those of a run on one thread count", out, threads, sorted(earlier))
    history.setdefault("threads", []).append([start, threads])
    ema.model.to(dev)
    if world > 1:
        model = DistributedDataParallel(policy, device_ids=[dev.index] if dev.type == "cuda" else None)
    else:
        model = policy

    sampler = DistributedSampler(ds, num_replicas=world, rank=rank, shuffle=True, seed=seed, drop_last=False)
    n_batches = len(sampler) // local_bs
    cached_epoch, order = -1, []

    def save(step: int) -> None:
        if rank != 0:
            return
        save_checkpoint(out, policy, ema_policy=ema.model, ema_step_count=ema.step_count, step=step, seed=seed,
                        dataset_fingerprint=fingerprint, optimizer=opt, lr_scheduler=sched,
                        extra={"history": history, "train_episodes": train_eps, "val_episodes": val_eps,
                               "cameras": cameras})

    bar = tqdm(total=tc.steps, initial=start, disable=not (progress and rank == 0), desc="train", unit="step",
               dynamic_ncols=True)
    t0, n_done = time.perf_counter(), 0
    policy.train()
    end = tc.steps if stop_at is None else min(tc.steps, max(stop_at, start))
    for step in range(start, end):
        epoch, b = divmod(step, n_batches)
        if epoch != cached_epoch:
            sampler.set_epoch(epoch)
            order, cached_epoch = list(sampler), epoch
        idx = order[b * local_bs:(b + 1) * local_bs]
        gen = torch.Generator().manual_seed(seed * 1_000_003 + step)
        rand = policy.training_randomness(tc.batch_size, gen)
        rand = {k: ({c: x[rank::world] for c, x in v.items()} if isinstance(v, dict) else v[rank::world])
                for k, v in rand.items()}
        loss = model(ds.get_batch(idx), rand)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if tc.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(policy.parameters(), tc.grad_clip)
        opt.step()
        sched.step()
        ema.step(policy)
        lv = loss.detach()
        if world > 1:
            dist.all_reduce(lv)
            lv = lv / world
        lv = float(lv)
        if not math.isfinite(lv):
            raise FloatingPointError(f"training loss became non-finite at step {step}")
        history["loss"].append(lv)
        n_done += 1
        bar.update(1)
        if rank == 0 and (step + 1) % 10 == 0:
            bar.set_postfix(loss=f"{np.mean(history['loss'][-10:]):.4f}",
                            steps_per_s=f"{n_done / (time.perf_counter() - t0):.2f}")
        last = step + 1 == end
        if val_ds is not None and rank == 0 and ((step + 1) % tc.val_every == 0 or last):
            history["val"].append([step + 1, validation_loss(ema.model, val_ds, tc.batch_size, tc.val_batches, seed)])
        if (step + 1) % tc.ckpt_every == 0 and not last:
            save(step + 1)
    bar.close()
    rate = n_done / max(time.perf_counter() - t0, 1e-9)
    result = TrainResult(checkpoint=out, steps=end, losses=list(history["loss"]),
                         val_losses=[tuple(v) for v in history["val"]], steps_per_s=rate)
    if rank == 0:
        eval_ds = val_ds if val_ds is not None else ds
        result.open_loop = open_loop_errors(ema.model, eval_ds, n_samples=64, seed=seed)
        history["open_loop"] = result.open_loop
        history["steps_per_s"] = rate
        save(end)
        result.plot = plot_losses(history, out.with_name(out.name + ".loss.png"))
        out.with_name(out.name + ".log.json").write_text(json.dumps(history, indent=1))
    if world > 1:
        dist.barrier()
    return result


def _check_config(path: Path, cfg: PolicyConfig, other: PolicyConfig, allowed: tuple[str, ...], action: str) -> None:
    """Raise CheckpointError when ``other`` (``path``'s config) differs from ``cfg`` outside ``allowed``."""
    diff = [k for k in config_diff(cfg, other) if k not in allowed]
    if diff:
        raise CheckpointError(f"{path}: cannot {action}: config differs in {diff}")


def _init_weights(src: Path, cfg: PolicyConfig, policy: DiffusionPolicy, ema: EMA, shape_meta: ShapeMeta,
                  dev: torch.device) -> dict:
    """Load ``src``'s deployed weights into ``policy`` and ``ema``; its provenance for the history."""
    ck = load_checkpoint(src, map_location=dev)
    _check_config(src, cfg, ck.config, FINE_TUNE_KEYS, "fine-tune from it")
    if ck.shape_meta.to_dict() != shape_meta.to_dict():
        raise CheckpointError(f"{src}: cannot fine-tune from it: observation / action shapes differ from the data's")
    weights = ck.deployed().state_dict()
    policy.load_state_dict(weights)
    ema.model.load_state_dict(weights)
    # the EMA continues at the decay it had reached, not from the fast-moving start of a fresh average
    ema.step_count = ck.ema_step_count or ck.step
    return {"path": str(src), "step": ck.step, "dataset_fingerprint": ck.dataset_fingerprint,
            "train_episodes": len(ck.extra.get("train_episodes", [])) + len(ck.extra.get("val_episodes", []))}


def _eval_indices(n: int, count: int, seed: int) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed + 7).permutation(n)[:count].astype(np.int64))


@torch.no_grad()
def validation_loss(policy: DiffusionPolicy, ds: SequenceDataset, batch_size: int, n_batches: int, seed: int) -> float:
    """Denoising loss on ``ds`` with fixed samples and noise (comparable across steps)."""
    was = policy.training
    policy.eval()
    gen = torch.Generator().manual_seed(seed + 12345)
    idx = _eval_indices(len(ds), batch_size * n_batches, seed)
    losses = []
    for i in range(0, len(idx), batch_size):
        chunk = idx[i:i + batch_size]
        # validated on the proprioception the deployed policy sees, with the same draws for any noise
        rand = policy.training_randomness(len(chunk), gen, augment_proprio=False)
        losses.append(float(policy.compute_loss(ds.get_batch(chunk), rand)) * len(chunk))
    policy.train(was)
    return float(sum(losses) / len(idx))


@torch.no_grad()
def open_loop_errors(policy: DiffusionPolicy, ds: SequenceDataset, n_samples: int = 64, seed: int = 0,
                     tilt_deg: float = 2.0) -> dict[str, float]:
    """Open-loop position errors (mm) of sampled action sequences vs. targets on ``ds``.

    ``pos_err_mm``: mean over samples and horizon of |p_pred - p_target|; ``hold_err_mm``: the same for
    the trivial prediction "stay at the last observed position"; ``spread_mm``: mean distance of the
    targets from their mean (the dataset's spread). What the prediction rests on:
    ``swap_images_err_mm`` is ``pos_err_mm`` with each sample's images replaced by another sample's
    (its own proprioception kept), ``swap_proprio_err_mm`` the same with the proprioception replaced
    (its own images kept); the same initial noise for all three. A policy that ignores its cameras
    has ``swap_images_err_mm == pos_err_mm``; one that continues its own motion (copycat) has a
    ``swap_proprio_err_mm`` near the spread. ``tilt_shift_mm``: how far the predicted positions move
    (mean over samples, horizon and two tilts) when the observed tool orientation of both steps is
    turned by ``tilt_deg`` about the world x or y axis, images and the rest kept (a surface tilted
    from where it was demonstrated, followed by the tool); 0 for a policy that does not observe it.
    """
    was = policy.training
    policy.eval()
    idx = _eval_indices(len(ds), n_samples, seed)
    b = ds.get_batch(idx)
    other = torch.roll(torch.arange(len(idx)), len(idx) // 2)

    def sample(images: dict[str, torch.Tensor], proprio: torch.Tensor) -> torch.Tensor:
        gen = torch.Generator().manual_seed(seed + 999)
        return policy.sample_actions(images, proprio, gen).cpu()[..., :3]

    target = b["action"][..., :3]
    own = sample(b["images"], b["proprio"])
    err = (own - target).norm(dim=-1).mean()
    swap_img = (sample({c: v[other] for c, v in b["images"].items()}, b["proprio"]) - target).norm(dim=-1).mean()
    swap_prop = (sample(b["images"], b["proprio"][other]) - target).norm(dim=-1).mean()
    cols = ds.shape_meta.proprio_slice("tool_rot6d")
    shifts = []
    for axis in (0, 1):
        rotvec = torch.zeros(len(idx), 3, dtype=torch.float64)
        rotvec[:, axis] = np.deg2rad(tilt_deg)
        turned = tilt_rot6d(b["proprio"], rotvec_to_matrix(rotvec).to(b["proprio"]), cols)
        shifts.append((sample(b["images"], turned) - own).norm(dim=-1).mean())
    policy.train(was)
    obs_idx, _ = ds.sample_indices(idx)
    last = ds.action[obs_idx[:, -1], :3][:, None, :]
    hold = (last - target).norm(dim=-1).mean()
    spread = (target - target.reshape(-1, 3).mean(0)).norm(dim=-1).mean()
    return {"pos_err_mm": float(err) * 1e3, "hold_err_mm": float(hold) * 1e3, "spread_mm": float(spread) * 1e3,
            "swap_images_err_mm": float(swap_img) * 1e3, "swap_proprio_err_mm": float(swap_prop) * 1e3,
            "tilt_shift_mm": float(torch.stack(shifts).mean()) * 1e3, "tilt_deg": float(tilt_deg),
            "n_samples": int(len(idx))}


def plot_losses(history: dict, path: Path) -> Path:
    """Save training (and validation) loss curves to ``path`` (PNG, log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loss = np.asarray(history["loss"], dtype=float)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    if len(loss):
        ax.plot(np.arange(1, len(loss) + 1), loss, alpha=0.3, label="train")
        w = max(1, len(loss) // 50)
        if len(loss) >= w:
            smooth = np.convolve(loss, np.ones(w) / w, mode="valid")
            ax.plot(np.arange(w, len(loss) + 1), smooth, label=f"train (mean of {w})")
    if history.get("val"):
        v = np.asarray(history["val"], dtype=float)
        ax.plot(v[:, 0], v[:, 1], "o-", label="validation (EMA)")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("denoising MSE")
    if ax.lines:
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def distributed_worker(rank: int, world: int, init_file: str, data: str, cfg_dict: dict, out: str, seed: int,
                       result_file: str) -> None:
    """Entry point for ``torch.multiprocessing.spawn``: gloo process group, train, write losses (rank 0)."""
    from scp_wbc.policy.config import config_from_dict

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        res = train(data, config_from_dict(copy.deepcopy(cfg_dict)), out, seed=seed, device="cpu", progress=False)
        if rank == 0:
            Path(result_file).write_text(json.dumps({"losses": res.losses}))
    finally:
        dist.destroy_process_group()
