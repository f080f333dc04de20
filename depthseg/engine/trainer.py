"""The training loop shared by every task: :func:`fit`.

One call trains a task for ``train.steps`` optimiser steps (or ``train.epochs`` epochs) in one process or, under
torchrun, in every process of a DistributedDataParallel run. Steps are counted from 1: the checkpoint
``step_<N>.pt`` holds the state after N optimiser steps. :func:`fit` reads as the run goes: set up (model, data,
optimiser), resume (:mod:`depthseg.engine.resume`), then for each epoch: train, validating
(:mod:`depthseg.engine.validation`) and saving at their intervals, and at the end validate and save. A validation
comes before the checkpoint of the same step, so that the checkpoint holds the best value so far.

Exit status (:attr:`FitResult.exit_code`): 0 when the run is complete; 3 (:data:`EXIT_PAUSED`) after
``stop_after`` steps with a checkpoint (the run is not complete, so ``train && evaluate`` stops);
``128 + signal`` (130 for SIGINT, 143 for SIGTERM) when a signal stopped it: the current step finishes, a
checkpoint is written, and schedulers see a pre-empted job. ``--resume auto`` continues either exactly.

Resume position: a checkpoint stores the epoch and the number of that epoch's samples already trained on (all
ranks together, ``sample_in_epoch``). A resume with the same global batch continues bit for bit. A resume with
another ``train.batch_size`` (or world size) continues with the epoch's next sample in batches of the new size;
when less than one new batch is left, the next epoch begins. Step counts (``train.steps``, ``checkpoint_every``,
the schedule) go on counting optimiser steps, so such a run is a well-defined continuation, not a replay of a run
with one batch size. In a distributed run rank 0 chooses the checkpoint and every rank loads that one.

Non-finite loss: the run stops with :class:`NonFiniteLossError` naming the step before that step updates the
weights; no checkpoint is written, so the newest checkpoint on disk is the last good one.

Host synchronisation: one per step (the stop request and the loss's finiteness, reduced over the ranks together);
the loss terms are summed on the device and read back every ``train.log_every`` steps.
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from depthseg.engine import checkpoint as ckpt
from depthseg.engine.config import TrainConfig, config_to_dict, config_to_yaml
from depthseg.engine.distributed import (
    DistInfo,
    all_gather_objects,
    any_flags,
    barrier,
    init_distributed,
    unwrap,
    wrap_model,
)
from depthseg.engine.logs import CONFIG_NAME, BestRecord, RunRecord, ScalarLog, write_run_json
from depthseg.engine.optim import build_optimizer
from depthseg.engine.resume import (
    agree_on_resume,
    check_resumable,
    config_changes,
    restore_optimisation,
    resume_position,
)
from depthseg.engine.sampling import ResumableSampler
from depthseg.engine.schedules import build_scheduler, lr_factor
from depthseg.engine.seeding import (
    SeededSamples,
    derive_seed,
    deterministic_cuda_setup,
    rng_state,
    seed_everything,
    set_rng_state,
    worker_init_fn,
)
from depthseg.engine.signals import StopRequest
from depthseg.engine.task import TOTAL, check_task, optional_hook, param_groups
from depthseg.engine.validation import BestTracker, check_metrics, run_validation, val_loader
from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_text

__all__ = ["EXIT_PAUSED", "FitResult", "NonFiniteLossError", "agree_on_resume", "fit", "to_device"]

#: exit status of a run paused by ``stop_after`` (``--stop-after``) after writing its checkpoint.
EXIT_PAUSED = 3


class NonFiniteLossError(DepthsegError):
    """The loss became NaN or infinite; the message names the step and the last good checkpoint."""


@dataclasses.dataclass
class FitResult:
    """What :func:`fit` returns.

    Attributes:
        status: ``completed``, ``interrupted`` (signal) or ``paused`` (``stop_after`` steps reached).
        step: optimiser steps taken in total. epoch: epoch at the end.
        checkpoint: the newest checkpoint written (None if none was). signum: the signal that stopped the run.
        metrics: the last validation's values (``val/<name>``). model: the trained, unwrapped module (on the device).
        best: the best checkpoint (``checkpoints/best.pt``) when ``train.monitor`` is set and one was written.
    """

    status: str
    step: int
    epoch: int
    checkpoint: Path | None
    signum: int | None = None
    metrics: dict[str, float] = dataclasses.field(default_factory=dict)
    model: nn.Module | None = None
    best: Path | None = None

    @property
    def exit_code(self) -> int:
        """0 when completed, :data:`EXIT_PAUSED` (3) when paused, ``128 + signal`` when interrupted by a signal."""
        if self.status == "interrupted":
            return 128 + (self.signum or signal.SIGTERM)
        return EXIT_PAUSED if self.status == "paused" else 0


def to_device(batch: Any, device: torch.device) -> Any:
    """Move the tensors of a batch (tensor, mapping, list, tuple, named tuple or dataclass, nested) to ``device``."""
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=device.type == "cuda")
    if isinstance(batch, Mapping):
        return type(batch)({k: to_device(v, device) for k, v in batch.items()})
    if isinstance(batch, tuple) and hasattr(batch, "_fields"):
        return type(batch)(*(to_device(v, device) for v in batch))
    if isinstance(batch, (list, tuple)):
        return type(batch)(to_device(v, device) for v in batch)
    if dataclasses.is_dataclass(batch) and not isinstance(batch, type):
        return dataclasses.replace(batch, **{f.name: to_device(getattr(batch, f.name), device)
                                             for f in dataclasses.fields(batch) if f.init})
    return batch


def _amp_dtype(cfg: TrainConfig, info: DistInfo, log: Callable[[str], None]) -> torch.dtype | None:
    if cfg.amp == "none":
        return None
    if info.device.type != "cuda":
        log(f"amp: train.amp={cfg.amp} needs CUDA; disabled on {info.device.type}, training in float32")
        return None
    return torch.bfloat16 if cfg.amp == "bf16" else torch.float16


def _mean_over_ranks(sums: Mapping[str, torch.Tensor], count: int, info: DistInfo) -> dict[str, float]:
    """The means of device-side sums over ``count`` steps and every rank: one all-reduce, one host sync."""
    names = sorted(sums)
    t = torch.stack([sums[n] for n in names] + [torch.tensor(float(count), dtype=torch.float64, device=info.device)])
    if info.distributed:
        dist.all_reduce(t)
    values = t.tolist()
    return {n: v / values[-1] for n, v in zip(names, values[:-1])}


def _step_flags(stop_requested: bool, total: torch.Tensor, info: DistInfo) -> tuple[bool, bool]:
    """(a stop was requested on some rank, the loss is non-finite on some rank): the step's one host sync."""
    flags = torch.stack([torch.tensor(float(stop_requested), device=total.device),
                         (~torch.isfinite(total.detach())).float()])
    if info.distributed:
        dist.all_reduce(flags, op=dist.ReduceOp.MAX)
    stop, bad = flags.tolist()
    return bool(stop), bool(bad)


def _total(terms: Any, task: object) -> torch.Tensor:
    if not isinstance(terms, Mapping) or TOTAL not in terms:
        got = f"keys {', '.join(map(repr, terms))}" if isinstance(terms, Mapping) else f"a {type(terms).__name__}"
        raise DepthsegError(f"task {type(task).__name__}: training_step returned {got}; it must return a dict with "
                            f"the loss to minimise under {TOTAL!r} (other keys are logged)")
    total = terms[TOTAL]
    if not isinstance(total, torch.Tensor) or total.numel() != 1:
        what = list(total.shape) if isinstance(total, torch.Tensor) else type(total).__name__
        raise DepthsegError(f"task {type(task).__name__}: training_step's {TOTAL!r} must be a scalar tensor, "
                            f"got {what}")
    return total


class _Training:
    """The state of one :func:`fit` call, in the order :func:`fit` uses it."""

    def __init__(self, task: object, config: Any, info: DistInfo, log: Callable[[str], None] | None) -> None:
        self.task, self.config, self.info, self.log = task, config, info, log
        self.cfg: TrainConfig = config.train
        self.run_dir = Path(self.cfg.output_dir)
        self.step = self.epoch = self.sample_in_epoch = 0
        self.status: str | None = None  # None while running
        self.signum: int | None = None
        self.metrics: dict[str, float] = {}
        self.best = BestTracker(self.cfg.monitor, self.cfg.monitor_mode)
        self.best_path: Path | None = None
        self.last_saved: Path | None = None
        self.saved_at = self.validated_at = -1
        self.bar: tqdm | None = None
        self.scalars: ScalarLog | None = None
        self.run_info: RunRecord = {}
        self.init_record: list[dict[str, Any]] = []
        self._sums: dict[str, torch.Tensor] = {}
        self._count, self._t_log = 0, time.perf_counter()

    def say(self, message: str) -> None:
        """A message of rank 0 (through ``log``, the progress bar, or stdout)."""
        if not self.info.is_main:
            return
        if self.log is not None:
            self.log(message)
        elif self.bar is not None:
            self.bar.write(message)
        else:
            print(message, flush=True)

    # ------------------------------------------------------------------------------------------------ set up

    def build(self, resume_path: Path | None, state: dict | None) -> None:
        """Model (the checkpoint's weights, or ``init_sources`` on a fresh start), data, optimiser, validation."""
        cfg, info = self.cfg, self.info
        if cfg.batch_size % info.world_size:
            raise DepthsegError(f"train.batch_size={cfg.batch_size} is not divisible by the world size "
                                f"{info.world_size} (the batch size is global)")
        self.per_rank = cfg.batch_size // info.world_size
        self.model = self._build_model(resume_path, state)
        self.plain = unwrap(self.model)
        self._build_data()
        if state is not None:
            self.step, self.epoch, self.sample_in_epoch = resume_position(state, cfg.batch_size, self.epoch_size,
                                                                          self.say)
            if cfg.steps and self.step >= cfg.steps:
                self.say(f"resume: the checkpoint is at step {self.step}, train.steps is {cfg.steps}: nothing left "
                         f"to train (raise train.steps to continue)")
        self._plan()
        self._build_optimisation()
        self._build_validation()

    def _build_model(self, resume_path: Path | None, state: dict | None) -> nn.Module:
        model = self.task.build_model()
        if state is not None:
            try:
                model.load_state_dict(state["model"])
            except RuntimeError as e:  # another architecture: name the checkpoint and the config differences
                changed = config_changes(state.get("config", {}), config_to_dict(self.config))
                first = str(e).strip().splitlines()[-1].strip()[:160]
                raise DepthsegError(
                    f"{resume_path}: its weights do not fit this model ({first})"
                    + (f"; config differs: {'; '.join(changed)}" if changed else "")) from None
            self.init_record = list(state.get("init_sources", []))
        else:
            self.init_record = self._initialise(model)
        return wrap_model(model, self.info, sync_bn=self.cfg.sync_bn,
                          find_unused_parameters=self.cfg.find_unused_parameters, log=self.say)

    def _initialise(self, model: nn.Module) -> list[dict[str, Any]]:
        """Apply the task's ``init_sources()`` on every rank; an error on any rank is raised on all."""
        hook = optional_hook(self.task, "init_sources")
        if hook is None:
            return []
        records: list[dict[str, Any]] = []
        outcome: tuple[str, str | None] = ("ok", None)
        try:
            taken: dict[str, str] = {}
            for source in hook():
                if not isinstance(source, ckpt.InitSource):
                    raise DepthsegError(f"task {type(self.task).__name__}: init_sources() must give "
                                        f"depthseg.engine.checkpoint.InitSource items, got {type(source).__name__}")
                records.append(ckpt.apply_init_source(model, source, taken))
        except DepthsegError as e:
            outcome = ("error", str(e))
        for rank, (kind, what) in enumerate(all_gather_objects(outcome, self.info)):
            if kind == "error":
                raise DepthsegError(f"init: rank {rank}: {what}" if self.info.distributed else f"init: {what}")
        for r in records:
            skipped = f", {r['skipped']} skipped (strict=False)" if r["skipped"] else ""
            mapping = ", ".join(f"{a}* -> {b}*" for a, b in r["key_map"].items())
            self.say(f"init: {r['tensors']} tensors from {r['path']} ({mapping}{skipped})")
        return records

    def _build_data(self) -> None:
        cfg, info = self.cfg, self.info
        dataset = self.task.train_dataset()
        self.sampler = ResumableSampler(dataset, num_replicas=info.world_size, rank=info.rank, seed=cfg.seed)
        self.epoch_size = self.sampler.total_size  # samples of an epoch, all ranks together (cut to the world size)
        self.steps_per_epoch = self.epoch_size // cfg.batch_size
        if self.steps_per_epoch == 0:
            raise DepthsegError(f"the training set ({len(dataset)} samples) is smaller than one global batch "
                                f"({cfg.batch_size})")
        self.loader = DataLoader(
            SeededSamples(dataset), batch_size=self.per_rank, sampler=self.sampler, drop_last=True,
            num_workers=cfg.workers, collate_fn=optional_hook(self.task, "collate_fn"), worker_init_fn=worker_init_fn,
            pin_memory=info.device.type == "cuda", persistent_workers=cfg.workers > 0,
            generator=torch.Generator().manual_seed(derive_seed(cfg.seed, "loader", info.rank)),
        )

    def _plan(self) -> None:
        """Total steps and the schedule; in epochs mode the run ends with epoch ``train.epochs``, so the steps left
        follow from the position (a resume with another batch size still stops at an epoch's end)."""
        cfg = self.cfg
        if cfg.steps:
            self.total_steps = cfg.steps
        elif self.epoch < cfg.epochs:
            self.total_steps = self.step + (self.epoch_size - self.sample_in_epoch) // cfg.batch_size + \
                (cfg.epochs - self.epoch - 1) * self.steps_per_epoch
        else:
            self.total_steps = self.step
        self.schedule_args = dict(
            schedule=cfg.schedule, total_steps=self.total_steps, power=cfg.poly_power, gamma=cfg.step_gamma,
            every=cfg.step_every or cfg.step_every_epochs * self.steps_per_epoch, warmup_steps=cfg.warmup_steps,
            warmup_factor=cfg.warmup_factor)

    def _build_optimisation(self) -> None:
        self.optimizer = build_optimizer(param_groups(self.task, self.plain), self.cfg)
        self.group_names = [g.get("name") or f"group{i}" for i, g in enumerate(self.optimizer.param_groups)]
        if len(set(self.group_names)) != len(self.group_names):
            raise DepthsegError(f"task {type(self.task).__name__}: param_groups() names must be unique, got "
                                f"{', '.join(self.group_names)}")
        self.scheduler = build_scheduler(self.optimizer, **self.schedule_args)
        self.amp_dtype = _amp_dtype(self.cfg, self.info, self.say)
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp_dtype == torch.float16)

    def _build_validation(self) -> None:
        cfg, info, name = self.cfg, self.info, type(self.task).__name__
        self.val_loader: DataLoader | None = None
        dataset = None
        if cfg.val_every and optional_hook(self.task, "val_dataset") is not None:
            dataset = self.task.val_dataset()
        if dataset is not None:
            if len(dataset) == 0:
                raise DepthsegError(f"task {name}: val_dataset() is empty")
            self.val_metrics = check_metrics(self.task.val_metrics(), name)
            for metric in self.val_metrics.values():
                metric.to(info.device)
            self.val_loader = val_loader(dataset, rank=info.rank, world_size=info.world_size,
                                         batch_size=self.per_rank, workers=cfg.workers,
                                         collate_fn=optional_hook(self.task, "collate_fn"),
                                         pin_memory=info.device.type == "cuda")
        elif cfg.monitor:
            raise DepthsegError(f"train.monitor={cfg.monitor}: task {name} has no validation set (val_dataset)")
        elif cfg.val_every:
            self.say(f"validation: task {name} has no validation set; train.val_every={cfg.val_every} does nothing")

    # ------------------------------------------------------------------------------------------------ resume

    def restore(self, path: Path, state: dict) -> None:
        """Optimiser, schedule and scaler states (with this config's hyper-parameters) and the best value."""
        changed = config_changes(state.get("config", {}), config_to_dict(self.config))
        if changed:
            self.say("resume: config differs from the checkpoint's: " + "; ".join(changed))
        restore_optimisation(self.optimizer, self.scheduler, self.scaler, state, path, self.group_names, self.say)
        # the schedule may have changed with the config (e.g. more steps): this step's rate from the new one
        factor = lr_factor(self.step, **self.schedule_args)
        for group, base in zip(self.optimizer.param_groups, self.scheduler.base_lrs):
            group["lr"] = base * factor
        self.best.load_state_dict(state.get("best"))
        best = self.run_dir / ckpt.CHECKPOINT_DIR / ckpt.BEST_NAME
        self.best_path = best if self.best.value is not None and best.is_file() else None
        if path.resolve().parent == (self.run_dir / ckpt.CHECKPOINT_DIR).resolve():
            self.last_saved, self.saved_at = path, self.step  # this run's folder already holds this step

    def restore_rng(self, state: dict) -> None:
        """RNG states, last, after everything that builds (and may draw); each rank gets its own back."""
        rngs = state["rng"]
        if len(rngs) == self.info.world_size:
            set_rng_state(rngs[self.info.rank])
        else:
            self.say(f"resume: checkpoint of {len(rngs)} processes, run of {self.info.world_size}: RNGs re-seeded, "
                     f"so the continuation is not bit-identical")
            seed_everything(derive_seed(self.cfg.seed, self.info.rank, self.step))

    def open_outputs(self, resume_path: Path | None) -> None:
        """Rank 0: the resolved config, the scalar log, ``run.json`` and the progress bar."""
        cfg, info = self.cfg, self.info
        if info.is_main:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.run_dir / CONFIG_NAME, config_to_yaml(self.config))
            self.scalars = ScalarLog(self.run_dir, resume_step=self.step if resume_path else None,
                                     tensorboard=cfg.tensorboard, log=self.say)
            self.run_info = {"status": "running", "step": self.step, "total_steps": self.total_steps,
                             "steps_per_epoch": self.steps_per_epoch, "world_size": info.world_size,
                             "device": str(info.device), "resumed_from": str(resume_path) if resume_path else None,
                             "init_sources": self.init_record, "checkpoint": None, "best": self._best_info()}
            write_run_json(self.run_dir, self.run_info)
            self.bar = tqdm(total=self.total_steps, initial=self.step, desc="train", dynamic_ncols=True,
                            disable=not cfg.progress, file=sys.stderr)
            where = f"{info.world_size} processes" if info.distributed else "1 process"
            self.say(f"train: {self.total_steps} steps ({self.steps_per_epoch} a epoch), global batch "
                     f"{cfg.batch_size} on {where}, device {info.device}"
                     + (f", resumed at step {self.step} from {resume_path}" if resume_path else ""))
        barrier(info)

    # ------------------------------------------------------------------------------------------------ train

    @property
    def running(self) -> bool:
        return self.status is None and self.step < self.total_steps

    def _autocast(self) -> contextlib.AbstractContextManager:
        return torch.autocast(self.info.device.type, dtype=self.amp_dtype) if self.amp_dtype else \
            contextlib.nullcontext()

    def _train_mode(self) -> None:
        self.model.train()
        if (hook := optional_hook(self.task, "on_train_mode")) is not None:
            hook(self.plain)

    def train_epoch(self, stop: StopRequest, stop_after: int | None, start_step: int) -> None:
        """Train from the current position to the epoch's end, a stop, a pause (``stop_after`` steps of this call
        after ``start_step``) or the last step; validate and save at their intervals on the way."""
        cfg, info = self.cfg, self.info
        # a signal that came while no batch ran (e.g. in a validation or a loader start) stops here too
        if any_flags([stop.requested], info)[0]:
            self.signum, self.status = stop.signum or signal.SIGTERM, "interrupted"
            return
        self._train_mode()
        self.sampler.set_epoch(self.epoch)
        self.sampler.set_start(self.sample_in_epoch)
        pass_start, pass_step = self.sample_in_epoch, self.step
        batches = iter(self.loader)
        while True:
            try:
                batch = next(batches)
            except StopIteration:
                if self.step == pass_step:  # never loop over an empty epoch
                    raise DepthsegError(
                        f"epoch {self.epoch} yielded no batch from sample {pass_start} of {self.epoch_size} "
                        f"(global batch {cfg.batch_size}); the training set changed size?") from None
                self.epoch, self.sample_in_epoch = self.epoch + 1, 0  # the loader ended the epoch first
                return
            except Exception as e:
                if not stop.requested or info.distributed:
                    raise  # (other ranks could not join a checkpoint now; torchrun stops them)
                # e.g. a worker killed by the job-wide signal before it could shield itself: the state is at a
                # step boundary, so the checkpoint written at the end is still exact
                self.say(f"train: data loader failed while stopping ({type(e).__name__}: {e})")
                self.signum, self.status = stop.signum, "interrupted"
                return
            stop_now = self._train_step(batch, stop)
            if cfg.val_every and self.step % cfg.val_every == 0:
                self.validate()
            if cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0:
                self.save()
            if stop_now:
                self.signum, self.status = stop.signum or signal.SIGTERM, "interrupted"  # maybe another rank's
            elif stop_after is not None and self.step - start_step >= stop_after and self.step < self.total_steps:
                self.status = "paused"
            if not self.running or self.sample_in_epoch == 0:  # stopped, done, or the epoch is complete
                return

    def _train_step(self, batch: Any, stop: StopRequest) -> bool:
        """One optimiser step; returns whether some rank asked to stop."""
        cfg, info = self.cfg, self.info
        batch = to_device(batch, info.device)
        with self._autocast():
            terms = self.task.training_step(self.model, batch)
        total = _total(terms, self.task)
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(total).backward()
        stop_now, bad = _step_flags(stop.requested, total, info)
        if bad:
            detail = ", ".join(f"{k}={float(torch.as_tensor(v).detach()):.6g}" for k, v in terms.items())
            good = ckpt.step_checkpoints(self.run_dir)
            kept = f"last good checkpoint {good[-1][1]}" if good else "no checkpoint was written yet"
            raise NonFiniteLossError(f"non-finite loss at step {self.step + 1} ({detail} on some rank); stopped "
                                     f"before updating the weights; {kept}")
        if cfg.grad_clip > 0:
            self.scaler.unscale_(self.optimizer)
            nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        lrs = [g["lr"] for g in self.optimizer.param_groups]
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        self.step += 1
        self.sample_in_epoch += cfg.batch_size
        if self.epoch_size - self.sample_in_epoch < cfg.batch_size:  # no full batch left: the epoch is done
            self.epoch, self.sample_in_epoch = self.epoch + 1, 0
        for k, v in terms.items():  # summed on the device: no host sync per term
            v = torch.as_tensor(v, device=info.device).detach().to(torch.float64)
            key = f"train/{k}"
            self._sums[key] = self._sums[key] + v if key in self._sums else v
        self._count += 1
        if self.bar is not None:
            self.bar.update(1)
        if self.step % cfg.log_every == 0 or self.step == self.total_steps:
            self._log_row(lrs)
        return stop_now

    def _log_row(self, lrs: list[float]) -> None:
        row = _mean_over_ranks(self._sums, self._count, self.info)
        now = time.perf_counter()
        row.update({"train/lr": lrs[0], "train/epoch": self.epoch + self.sample_in_epoch / self.epoch_size,
                    "train/steps_per_s": self._count / max(now - self._t_log, 1e-9)})
        row.update({f"lr/{name}": lr for name, lr in zip(self.group_names, lrs)})
        if self.scalars is not None:
            self.scalars.write(self.step, row)
        if self.bar is not None:
            self.bar.set_postfix(loss=f"{row[f'train/{TOTAL}']:.4g}", lr=f"{lrs[0]:.3g}")
        self._sums, self._count, self._t_log = {}, 0, now

    # ------------------------------------------------------------------------------------------- validate, save

    def validate(self) -> None:
        """The engine's validation loop on every rank; logs ``val/...`` and writes ``best.pt`` on a new best."""
        self.validated_at = self.step
        if self.val_loader is None:
            return
        saved_rng = rng_state()  # validation must not shift the training's random streams
        self.metrics = run_validation(self.plain, self.val_loader, self.val_metrics, self.task.validation_step,
                                      lambda b: to_device(b, self.info.device), self._autocast())
        set_rng_state(saved_rng)
        self._train_mode()
        improved = self.best.update(self.metrics, self.step)
        if not self.info.is_main:
            return
        if self.scalars is not None:
            self.scalars.write(self.step, self.metrics)
        self.say(f"step {self.step}: " + ", ".join(f"{k}={v:.6g}" for k, v in self.metrics.items()))
        if improved:
            self.best_path = ckpt.save_best(self.run_dir, {
                "step": self.step, "epoch": self.epoch, "model": self.plain.state_dict(),
                "config": config_to_dict(self.config), "monitor": self.cfg.monitor,
                "monitor_mode": self.cfg.monitor_mode, "value": self.best.value, "metrics": dict(self.metrics)})
            self.say(f"step {self.step}: best {self.cfg.monitor}={self.best.value:.6g}: {self.best_path}")
            self.run_info["best"] = self._best_info()
            write_run_json(self.run_dir, self.run_info)

    def _best_info(self) -> BestRecord | None:
        if self.best.value is None:
            return None
        return {"monitor": self.cfg.monitor, "value": self.best.value, "step": self.best.step,
                "checkpoint": str(self.best_path) if self.best_path else None}

    def save(self) -> None:
        """A step checkpoint (every rank's RNG states gathered on rank 0)."""
        rngs = all_gather_objects(rng_state(), self.info)
        if self.info.is_main:
            self.last_saved = ckpt.save_checkpoint(self.run_dir, {
                "step": self.step, "epoch": self.epoch, "sample_in_epoch": self.sample_in_epoch,
                "world_size": self.info.world_size, "total_steps": self.total_steps,
                "model": self.plain.state_dict(), "optimizer": self.optimizer.state_dict(),
                "scheduler": self.scheduler.state_dict(), "scaler": self.scaler.state_dict(), "rng": rngs,
                "best": self.best.state_dict(), "init_sources": self.init_record,
                "config": config_to_dict(self.config)}, keep_last=self.cfg.keep_last)
            self.run_info.update(step=self.step, checkpoint=str(self.last_saved))
            write_run_json(self.run_dir, self.run_info)
        self.saved_at = self.step

    # ------------------------------------------------------------------------------------------------ end

    def finish(self) -> FitResult:
        """The closing validation (a complete run) and checkpoint, the last message, and the result."""
        status = self.status or "completed"
        if status == "completed" and self.cfg.val_every and self.validated_at != self.step:
            self.validate()
        if self.saved_at != self.step:
            self.save()
        if status == "interrupted":
            self.say(f"train: stopped by {signal.Signals(self.signum).name} at step {self.step}; checkpoint "
                     f"{self.last_saved}; continue with --resume auto")
        elif status == "paused":
            self.say(f"train: paused after {self.step} steps; checkpoint {self.last_saved}; continue with --resume "
                     f"auto (exit status {EXIT_PAUSED})")
        else:
            self.say(f"train: finished {self.step} steps; checkpoint {self.last_saved}")
        if self.info.is_main:
            self.run_info.update(status=status, step=self.step, metrics=self.metrics, best=self._best_info())
            write_run_json(self.run_dir, self.run_info)
        return FitResult(status, self.step, self.epoch, self.last_saved, self.signum, self.metrics, self.plain,
                         self.best_path)

    def record_failure(self, e: BaseException) -> None:
        if self.info.is_main and self.run_info:
            self.run_info.update(status="failed", error=f"{type(e).__name__}: {e}")
            with contextlib.suppress(Exception):
                write_run_json(self.run_dir, self.run_info)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.scalars is not None:
            self.scalars.close()


def fit(task: object, config: Any, *, resume: str | Path | None = None, stop_after: int | None = None,
        log: Callable[[str], None] | None = None) -> FitResult:
    """Train ``task`` with the ``train`` section of ``config``.

    Args:
        task: the model, data, loss and optional validation (see :class:`depthseg.engine.task.Task`).
        config: the task's frozen config dataclass; its ``train`` field is a :class:`TrainConfig`. The whole
            config is written to ``<output_dir>/config.yaml`` and into every checkpoint.
        resume: a checkpoint path, ``"auto"`` (the run's newest checkpoint, or a fresh start when none), or
            None (fresh start; refuses a run folder that already has checkpoints).
        stop_after: pause (with a checkpoint) after this many steps of this call, e.g. for time-limited jobs.
        log: where rank 0's messages go (default: the progress bar's ``write`` or stdout).

    Returns:
        A :class:`FitResult`; ``exit_code`` is what a command should return.

    Raises:
        NonFiniteLossError: the loss became NaN or infinite.
        DepthsegError: bad set-up (a public task method that is no hook, batch size not divisible by the world
            size, dataset smaller than a batch, unreadable checkpoint or init source, existing run without
            ``resume``).
    """
    check_task(task)
    cfg: TrainConfig = config.train
    cublas_set = False
    if cfg.deterministic and cfg.device != "cpu" and torch.cuda.is_available():
        cublas_set = deterministic_cuda_setup()  # before CUDA starts in this process
    created_group = not dist.is_initialized()
    info = init_distributed(cfg.device)
    created_group = created_group and dist.is_initialized()
    run = _Training(task, config, info, log)
    try:
        if cublas_set:
            run.say("deterministic: CUBLAS_WORKSPACE_CONFIG=:4096:8 set for cuBLAS")
        seed_everything(cfg.seed + info.rank)
        if cfg.deterministic:
            torch.use_deterministic_algorithms(True)
            torch.backends.cudnn.benchmark = False
        resume_path, state = agree_on_resume(resume, run.run_dir, info)
        if state is not None:
            check_resumable(resume_path, state)
        run.build(resume_path, state)
        if state is not None:
            run.restore(resume_path, state)
        run.open_outputs(resume_path)
        if state is not None:
            run.restore_rng(state)
        start_step = run.step
        with StopRequest() as stop:
            while run.running:  # each epoch: train, validating and saving at their intervals
                run.train_epoch(stop, stop_after, start_step)
        return run.finish()  # the last validation, then the last checkpoint
    except BaseException as e:
        run.record_failure(e)
        raise
    finally:
        run.close()
        if created_group:
            dist.destroy_process_group()
