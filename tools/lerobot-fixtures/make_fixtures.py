"""Make the LeRobot parity fixtures of rail-policy (crates/rail-policy/tests/fixtures/lerobot-*).

Builds a small LeRobot Diffusion Policy (state + environment-state inputs, as LeRobot requires
for state-only tasks), perturbs every parameter away from its initial value (GroupNorm affine
and biases included, so a mis-mapped tensor cannot hide), saves it as a pretrained directory
in the layout of the installed LeRobot (>= 0.4: normaliser stats in the processor files;
<= 0.3: stats inside model.safetensors), and records, for a few observation windows and fixed
initial noise, the actions LeRobot's PyTorch model produces.

Usage (needs torch and lerobot from PyPI; CI does not run this, it uses the committed output):
    python -m venv venv && venv/bin/pip install "lerobot==0.4.4"
    venv/bin/python tools/lerobot-fixtures/make_fixtures.py --out crates/rail-policy/tests/fixtures/lerobot-0.4
    # the 0.3 layout: pip install --no-deps --target le03 "lerobot==0.3.3", then
    PYTHONPATH=le03 venv/bin/python tools/lerobot-fixtures/make_fixtures.py --out crates/rail-policy/tests/fixtures/lerobot-0.3
"""

import argparse
import inspect
import json
from pathlib import Path

import lerobot
import torch

from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature

def lerobot_version():
    from importlib.metadata import version

    try:
        return lerobot.__version__
    except AttributeError:
        return version("lerobot")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--inference-steps", type=int, default=10)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ver = lerobot_version()
    major_minor = tuple(int(x) for x in ver.split(".")[:2])
    new_layout = major_minor >= (0, 4)

    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    torch.manual_seed(args.seed)
    state_dim, env_dim, action_dim = 4, 2, 2
    cfg = DiffusionConfig(
        input_features={
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(state_dim,)),
            "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(env_dim,)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))},
        n_obs_steps=2,
        horizon=16,
        n_action_steps=8,
        down_dims=(16, 32),
        kernel_size=3,
        n_groups=4,
        diffusion_step_embed_dim=16,
        noise_scheduler_type="DDIM",
        num_inference_steps=args.inference_steps,
        device="cpu",
    )
    g = torch.Generator().manual_seed(args.seed + 1)
    stats = {
        "observation.state": {
            "min": torch.tensor([-1.0, -2.0, -5.0, -5.0]),
            "max": torch.tensor([3.0, 2.0, 5.0, 4.0]),
            "mean": torch.zeros(state_dim),
            "std": torch.ones(state_dim),
        },
        "observation.environment_state": {
            "min": torch.tensor([-1.5, 0.0]),
            "max": torch.tensor([1.5, 2.5]),
            "mean": torch.zeros(env_dim),
            "std": torch.ones(env_dim),
        },
        "action": {
            "min": torch.tensor([-1.0, -0.5]),
            "max": torch.tensor([1.0, 1.5]),
            "mean": torch.zeros(action_dim),
            "std": torch.ones(action_dim),
        },
    }
    if new_layout:
        policy = DiffusionPolicy(cfg)
    else:
        policy = DiffusionPolicy(cfg, dataset_stats={k: {s: v.numpy() for s, v in d.items()} for k, d in stats.items()})
    policy.eval()
    with torch.no_grad():
        for name, p in policy.named_parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g))
    policy.save_pretrained(out)
    if new_layout:
        from lerobot.policies.factory import make_pre_post_processors

        pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
        pre.save_pretrained(out)
        post.save_pretrained(out)

    # Observation windows (raw units) and initial noise; the expected actions are the whole
    # denoised horizon (unnormalised) and LeRobot's executed slice.
    cases = []
    for k in range(3):
        state = torch.rand((1, cfg.n_obs_steps, state_dim), generator=g) * 4.0 - 1.0
        env = torch.rand((1, cfg.n_obs_steps, env_dim), generator=g) * 2.0 - 0.5
        noise_seed = 1000 + k
        noise = torch.randn((1, cfg.horizon, action_dim), generator=torch.Generator().manual_seed(noise_seed))
        raw = {"observation.state": state, "observation.environment_state": env}
        with torch.no_grad():
            if new_layout:
                # The processor normalises every key it is given; windows go through it
                # frame by frame, as select_action sees them.
                frames = []
                for i in range(cfg.n_obs_steps):
                    f = pre({"observation.state": state[0, i], "observation.environment_state": env[0, i]})
                    frames.append(f)
                batch = {key: torch.stack([f[key][0] for f in frames], dim=0)[None] for key in raw}
            else:
                batch = policy.normalize_inputs(dict(raw))
            global_cond = policy.diffusion._prepare_global_conditioning(batch)
            if "noise" in inspect.signature(policy.diffusion.conditional_sample).parameters:
                sample = policy.diffusion.conditional_sample(1, global_cond=global_cond, noise=noise.clone())
            else:
                # <= 0.3 draws the prior itself: the same generator seed gives the same noise
                # (DDIM with eta 0 draws nothing else).
                gen = torch.Generator().manual_seed(noise_seed)
                sample = policy.diffusion.conditional_sample(1, global_cond=global_cond, generator=gen)
            start = cfg.n_obs_steps - 1
            executed = sample[:, start : start + cfg.n_action_steps]
            if new_layout:
                full = post(sample[0])
                executed = post(executed[0])
            else:
                full = policy.unnormalize_outputs({"action": sample})["action"][0]
                executed = policy.unnormalize_outputs({"action": executed})["action"][0]
        cases.append(
            {
                "state": state[0].tolist(),
                "environment_state": env[0].tolist(),
                "noise": noise[0].tolist(),
                "horizon_actions": full.tolist(),
                "executed_actions": executed.tolist(),
            }
        )
    (out / "parity.json").write_text(
        json.dumps({"lerobot_version": ver, "torch_version": torch.__version__, "cases": cases}, indent=1)
    )
    print(f"lerobot {ver}: wrote {out} ({sorted(p.name for p in out.iterdir())})")


if __name__ == "__main__":
    main()
