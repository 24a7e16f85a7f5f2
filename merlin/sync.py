"""The synchronous learner (``--algo a2c``): one process, B episodes as tensors, one update a rollout.

A3C's workers each act on a few episodes and apply their own gradients to shared weights
without locks. Here one process steps ``workers × envs_per_worker`` episodes together in a
:class:`gridnav.env.GridVectorEnv` on the training device (CPU or CUDA) and makes one update
from all their ``t_max``-step rollouts, with the same n-step returns (truncated episodes
bootstrapped from their last state), the same loss (:func:`merlin.learner.actor_critic_loss`: its
routing of the RL, room-classifier and next-best-action terms), gradient clip, optimiser
and learning-rate schedule. Episodes are drawn over the rooms uniformly at random (A3C's
workers take their rooms in turn). :class:`Synchronous` reports finished episodes and loss
statistics as A3C's workers do, so the trainer's bookkeeping (metrics, checkpoints,
convergence, frozen evaluations) is the same for both.

Past one process (``torchrun --nproc-per-node N -m gridnav train --algo a2c ...``: gloo on
the CPU, NCCL on GPUs), each rank steps its share of the episodes (B / N), the ranks' gradients
are summed (``loss_reduction = "sum"``) or averaged (``"mean"``) before the clip, so that the
update is the one a single process would make on the union of their batches; rank 0 gathers
the finished episodes and loss statistics, writes metrics and checkpoints, and decides when
to stop, and every rank stops with it.
"""

import os

import torch

from gridnav.env.vector_env import GridVectorEnv
from gridnav.errors import GridnavError

from .learner import (
    LossSums,
    actor_critic_loss,
    apply_update,
    curriculum_limits,
    episode_record,
    farthest_distances,
    gae,
    n_step_returns,
    ppo_loss,
)
from .models import images


def world() -> tuple[int, int, int]:
    """(rank, world size, local rank) from torchrun's environment; (0, 1, 0) without it."""
    return (int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)),
            int(os.environ.get("LOCAL_RANK", 0)))


def start_distributed(device: torch.device) -> torch.device:
    """Join torchrun's process group (NCCL for CUDA, gloo for the CPU); a CUDA device becomes
    this rank's ``cuda:LOCAL_RANK``."""
    import datetime

    import torch.distributed as dist

    _, _, local = world()
    if device.type == "cuda":
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", timeout=datetime.timedelta(minutes=30))
    return device


def all_reduce_gradients(model, reduction: str, size: int):
    """Sum the ranks' gradients (the gradient of a summed loss over the union of their
    batches), or average them for a loss that is a mean over equal batches."""
    import torch.distributed as dist

    for p in model.parameters():
        if p.grad is not None:
            dist.all_reduce(p.grad, op=dist.ReduceOp.SUM)
            if reduction == "mean":
                p.grad.div_(size)


def normalise_advantages(advantages: torch.Tensor, size: int = 1) -> torch.Tensor:
    """(A − mean) / std over the rollout; with ``size`` > 1 ranks, the mean and std of every
    rank's samples together (so that the ranks' minibatches are those of one process)."""
    moments = torch.stack([advantages.sum(), advantages.pow(2).sum(),
                           torch.tensor(float(len(advantages)), device=advantages.device)]).double()
    if size > 1:
        import torch.distributed as dist

        on = moments if dist.get_backend() == "nccl" else moments.cpu()
        dist.all_reduce(on, op=dist.ReduceOp.SUM)
        moments = on.to(advantages.device)
    mean = moments[0] / moments[2]
    std = (moments[1] / moments[2] - mean.pow(2)).clamp_min(0).sqrt()
    return ((advantages - mean) / (std + 1e-8)).float()


def _gather(value, size: int) -> list:
    import torch.distributed as dist

    gathered = [None] * size
    dist.all_gather_object(gathered, value)
    return gathered


class Synchronous:
    """A2C on a GridVectorEnv (see the module docstring). ``reports()`` yields what the
    trainer's main loop reads: ("episode", room, result), ("losses", room, sums) and finally
    ("done", 0, None); ``step`` and ``updates`` count env steps and optimiser updates."""

    def __init__(self, config, environments, model, optimizer, start_step: int, start_updates: int, device):
        self.config, self.model, self.optimizer, self.device = config, model, optimizer, device
        self.n_envs = len(environments)
        self.rank, self.size, _ = world()
        episodes = config.workers * config.envs_per_worker
        if episodes % self.size:
            raise GridnavError(f"{episodes} episodes (workers x envs_per_worker) cannot be split over {self.size} "
                               f"ranks; choose a multiple of {self.size}")
        self.vec = GridVectorEnv(environments=environments, num_envs=episodes // self.size,
                                 max_steps=config.max_steps, rewards=config.rewards(), device=device)
        self.step, self.updates = int(start_step), int(start_updates)
        self.farthest = farthest_distances(environments)
        self._stopped = False
        self.lr_scale = 1.0  # the finishing phase's factor (finish_steps), rank 0's on every rank
        if self.size > 1:  # every rank starts from rank 0's weights; each samples its own actions
            import torch.distributed as dist

            for p in model.parameters():
                dist.broadcast(p.data, 0)
            torch.manual_seed(config.seed * 1009 + self.rank)
        self.vec.max_distance = curriculum_limits(config, self.step, self.farthest)
        # a resumed run starts fresh episodes, seeded by the step it resumes from (and the rank)
        self.obs, self.info = self.vec.reset(seed=(config.seed * 1_000_003 + self.step + 7919 * self.rank) % 2**62)
        t, b, side = config.t_max, self.vec.num_envs, self.vec.image_size
        dev = self.vec.device

        def zeros(*shape, dtype=torch.float32):
            return torch.zeros(shape, dtype=dtype, device=dev)

        self.currents = zeros(t, b, side, side, 3, dtype=torch.uint8)
        # each episode's target view once (B at the start, one more per episode that ends), and
        # per sample the index of its own among them
        self.targets = zeros((t + 1) * b, side, side, 3, dtype=torch.uint8)
        self.target_index = zeros(t, b, dtype=torch.int64)
        self.n_targets = 0
        self.actions, self.rooms = zeros(t, b, dtype=torch.int64), zeros(t, b, dtype=torch.int64)
        self.optimal = zeros(t, b, 4, dtype=torch.bool)
        self.rewards, self.truncated_value = zeros(t, b), zeros(t, b)
        self.log_probs, self.values = zeros(t, b), zeros(t, b)  # log π(a) and V(s) when acting (for PPO)
        self.terminated, self.truncated = zeros(t, b, dtype=torch.bool), zeros(t, b, dtype=torch.bool)

    def start(self):
        pass

    def stop(self):
        self._stopped = True

    def scale_lr(self, factor: float):
        self.lr_scale = float(factor)

    def close(self):
        self.vec.close()

    def _collect(self) -> tuple[list, torch.Tensor]:
        """One rollout of t_max steps of every episode, without gradients; returns the
        finished episodes and V(s_T) of the last states."""
        model, vec, with_optimal = self.model, self.vec, self.config.aux_actions > 0 or self.config.imitation > 0
        obs, info, finished = self.obs, self.info, []
        vec.max_distance = curriculum_limits(self.config, self.step, self.farthest)
        self.truncated_value.zero_()
        b = vec.num_envs
        self.targets[:b] = obs["target"]
        self.n_targets = b
        slot_target = torch.arange(b, device=self.targets.device)
        with torch.no_grad():
            codes = model.encode_target(images(obs["target"]))
            for t in range(self.config.t_max):
                self.currents[t], self.rooms[t] = obs["current"], info["env_index"]
                self.target_index[t] = slot_target
                if with_optimal:
                    self.optimal[t] = vec.optimal_actions()
                out = model(images(obs["current"]), env_index=self.rooms[t], target_code=codes, act_only=True)
                self.actions[t] = torch.multinomial(out["policy"], 1).squeeze(1)
                self.log_probs[t] = out["policy"].gather(1, self.actions[t, :, None]).squeeze(1).clamp_min(1e-8).log()
                self.values[t] = out["value"]
                obs, reward, terminated, truncated, infos = vec.step(self.actions[t])
                self.rewards[t], self.terminated[t], self.truncated[t] = reward, terminated, truncated
                done = terminated | truncated
                if done.any():
                    rows = torch.nonzero(done).squeeze(1)
                    cut = torch.nonzero(truncated).squeeze(1)
                    if len(cut):  # the episode did not end at a target: bootstrap from its last state
                        self.truncated_value[t, cut] = model(images(infos["final_obs"]["current"][cut]),
                                                             env_index=self.rooms[t, cut],
                                                             target_code=codes[cut], act_only=True)["value"]
                    final = {k: infos["final_info"][k][rows].cpu().numpy()
                             for k in ("env_index", "steps", "collisions", "shortest_path")}
                    success = terminated[rows].cpu().numpy()
                    finished.extend(episode_record(final["env_index"][j], success[j], final["steps"][j],
                                                   final["collisions"][j], final["shortest_path"][j])
                                    for j in range(len(rows)))
                    codes[rows] = model.encode_target(images(obs["target"][rows]))
                    new = torch.arange(self.n_targets, self.n_targets + len(rows), device=slot_target.device)
                    self.targets[new] = obs["target"][rows]
                    slot_target[rows] = new
                    self.n_targets += len(rows)
                info = infos
            bootstrap = model(images(obs["current"]), env_index=info["env_index"], target_code=codes,
                              act_only=True)["value"]
        self.obs, self.info = obs, info
        return finished, bootstrap

    def batch(self, bootstrap) -> tuple:
        """The arguments of :func:`merlin.learner.actor_critic_loss` after the last rollout
        (``bootstrap``: V(s_T)): its views, each episode's target once, the n-step returns."""
        returns = n_step_returns(self.rewards, self.terminated, self.truncated, bootstrap, self.truncated_value,
                                 self.config.gamma)
        return (images(self.currents.reshape((-1,) + tuple(self.currents.shape[2:]))),
                images(self.targets[:self.n_targets]), self.actions.reshape(-1), self.rooms.reshape(-1),
                returns.reshape(-1), self.optimal.reshape(-1, 4), self.target_index.reshape(-1))

    def reports(self):
        config, model = self.config, self.model
        sums = LossSums(self.n_envs)

        def reduce_gradients():
            all_reduce_gradients(model, config.loss_reduction, self.size)

        while self.step < config.steps and not self._stop_now():
            # 1. rollout
            finished, bootstrap = self._collect()
            self.step += self.actions.numel() * self.size
            # 2. returns and losses
            loss, terms = actor_critic_loss(model, config, *self.batch(bootstrap))
            # 3. step (with several ranks, on the gradients of all of them)
            lr = apply_update(model, self.optimizer, config, loss, self.step, self.lr_scale,
                              reduce_gradients if self.size > 1 else None)
            self.updates += 1
            # 4. log, per environment (rank 0 gathers every rank's)
            sums.add(self.rooms, terms)
            if self.size > 1:
                finished = [item for part in _gather(finished, self.size) for item in part]
            if sums.due:
                if self.size > 1:
                    sums.total(_gather(sums.sums, self.size))
                yield from sums.reports(lr)
            for room, result in finished:
                yield "episode", room, dict(result, step=self.step)
        yield "done", 0, None

    def _stop_now(self) -> bool:
        """Whether to stop: this process was told to, or (with several ranks) rank 0 was; with
        several ranks, every rank also takes the smallest learning-rate factor (rank 0's)."""
        if self.size == 1:
            return self._stopped
        import torch.distributed as dist

        flag = torch.tensor([float(self._stopped), -self.lr_scale], dtype=torch.float64,
                            device=self.device if self.device.type == "cuda" else "cpu")
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        self.lr_scale = -float(flag[1])
        return bool(flag[0] > 0)


class Proximal(Synchronous):
    """PPO (``--algo ppo``; Schulman et al. 2017) on the synchronous learner's rollouts: the
    same vector environment, acting and bookkeeping as :class:`Synchronous`, but each rollout
    of ``t_max`` steps of every episode gives generalised advantage estimates (``gae_lambda``)
    and is learnt from in ``ppo_epochs`` passes, each split at random into ``ppo_minibatches``
    minibatches of one update each, with the clipped objective (``ppo_clip``;
    :func:`merlin.learner.ppo_loss`). The advantages are normalised over the rollout (of every
    rank together); the returns the value learns are A + V_old. Under torchrun each rank's
    minibatches are its share of the union's, and their gradients are reduced before the clip
    as :class:`Synchronous` does."""

    def __init__(self, config, *args, **kwargs):
        super().__init__(config, *args, **kwargs)
        if self.actions.numel() % config.ppo_minibatches:  # this rank's share of the episodes
            raise GridnavError(f"ppo_minibatches {config.ppo_minibatches} does not divide each of the {self.size} "
                               f"ranks' {self.actions.numel()} samples a rollout into equal minibatches")

    def reports(self):
        config, model = self.config, self.model
        sums = LossSums(self.n_envs)
        flat = {"current": self.currents.reshape((-1,) + tuple(self.currents.shape[2:])),
                "actions": self.actions.reshape(-1), "rooms": self.rooms.reshape(-1),
                "optimal": self.optimal.reshape(-1, 4), "old": self.log_probs.reshape(-1),
                "target": self.target_index.reshape(-1)}
        samples = self.actions.numel()  # this rank's; a minibatch is its share of the union's
        size = samples // config.ppo_minibatches

        def reduce_gradients():
            all_reduce_gradients(model, config.loss_reduction, self.size)

        while self.step < config.steps and not self._stop_now():
            finished, bootstrap = self._collect()
            self.step += samples * self.size
            advantages = gae(self.rewards, self.values, self.terminated, self.truncated, self.truncated_value,
                             bootstrap, config.gamma, config.gae_lambda)
            returns = (advantages + self.values).reshape(-1)
            normalised = normalise_advantages(advantages.reshape(-1), self.size)
            for _ in range(config.ppo_epochs):
                for rows in torch.randperm(samples, device=self.actions.device).split(size):
                    distinct, index = torch.unique(flat["target"][rows], return_inverse=True)
                    loss, terms = ppo_loss(model, config, images(flat["current"][rows]),
                                           images(self.targets[distinct]), flat["actions"][rows],
                                           flat["rooms"][rows], returns[rows], normalised[rows], flat["old"][rows],
                                           flat["optimal"][rows], index)
                    lr = apply_update(model, self.optimizer, config, loss, self.step, self.lr_scale,
                                      reduce_gradients if self.size > 1 else None)
                    self.updates += 1
                    sums.add(flat["rooms"][rows], terms)
                    if sums.due:
                        if self.size > 1:
                            sums.total(_gather(sums.sums, self.size))
                        yield from sums.reports(lr)
            if self.size > 1:
                finished = [item for part in _gather(finished, self.size) for item in part]
            for room, result in finished:
                yield "episode", room, dict(result, step=self.step)
        yield "done", 0, None
