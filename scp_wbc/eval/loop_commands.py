"""``scp-wbc run`` (one closed-loop episode), ``scp-wbc demo`` (what ``make demo`` runs) and
``scp-wbc report`` (tables and figures from evaluation directories); also adds the learned
methods (and ``--checkpoint``, ``--workers``, robustness options) to ``scp-wbc eval``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

LEARNED = ("scp", "dp", "mdp", "acp")
#: ``demo``'s inference latency in simulated time (s): about what one inference of the cpu-preset
#: policy takes on two cores, fixed so that the machine's speed and load do not change the demo's episode.
DEMO_LATENCY = 0.05
METHOD_CHOICES = ("scp", "dp", "mdp", "acp", "expert")
#: scp_wbc.eval.runner.CONTACT_FRAMES, spelled out so that the CLI starts without importing the runner
CONTACT_FRAMES = ("tool", "reference")


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _latency(text: str) -> str | float:
    if text == "measured":
        return text
    v = _float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"latency must be >= 0 s or 'measured', got {text!r}")
    return v


def _add_world_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("robustness (the world differs from the demonstrations)")
    g.add_argument("--surface-offset-mm", type=_float, default=0.0,
                   help="move the surface along its normal by this many mm (+ towards the robot)")
    g.add_argument("--surface-tilt-deg", type=_float, default=0.0, help="tilt the surface about its local x axis")
    g.add_argument("--torque-noise", type=_float, default=0.0, help="std of the joint-torque sensor noise, N m")
    g.add_argument("--push", type=_float, nargs=3, default=None, metavar=("FX", "FY", "FZ"),
                   help="push on the tool (N, world) for 0.2 s, 1 s after the first contact")


def _add_method_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--method-option", action="append", default=[], metavar="KEY=VALUE", dest="method_option",
                   help="override a field of the method's config (on top of the task file's scp: or acp: "
                        "section), e.g. free_distance=[0.03,0.06] "
                        "(scp: scp_wbc.methods.scp.SCPConfig; mdp: primitive.KEY=VALUE only, "
                        "scp_wbc.methods.mdp.MDPConfig; acp: scp_wbc.methods.acp.ACPConfig; repeatable)")


def _add_policy_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--inference-steps", type=int, default=None, metavar="N",
                   help="DDIM denoising steps per inference for scp/dp/mdp/acp (default: the checkpoint's "
                        "diffusion.inference_steps, 16 in both presets; at most its train_steps); inference "
                        "time grows in proportion")
    p.add_argument("--action-horizon", type=int, default=None, metavar="N",
                   help="policy steps (0.1 s each) executed of every inference before the next takes over, "
                        "for scp/dp/mdp/acp (T_a; default 8; from 2 to the policy's pred_horizon, 16): fewer "
                        "replan more often")


def _add_loop_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("controller")
    g.add_argument("--contact-frame", choices=CONTACT_FRAMES, default=None,
                   help="where the controller's contact frame is taken: 'tool' (default; the commanded surface "
                        "point nearest the tool over the last second) or 'reference' (under the reference, as "
                        "every evaluation before this option ran; scp_wbc.eval.runner.LoopConfig)")
    g.add_argument("--controller-option", action="append", default=[], metavar="KEY=VALUE",
                   dest="controller_option",
                   help="override a key of the task's controller block, e.g. normal_alignment.kp=1000 "
                        "(scp_wbc.control.config.ControllerConfig; repeatable)")


def _disturbances(args: argparse.Namespace) -> dict[str, Any]:
    d: dict[str, Any] = {}
    if getattr(args, "surface_offset_mm", 0.0):
        d["surface_offset"] = args.surface_offset_mm / 1000.0
    if getattr(args, "surface_tilt_deg", 0.0):
        d["surface_tilt_deg"] = args.surface_tilt_deg
    if getattr(args, "torque_noise", 0.0):
        if args.torque_noise < 0:
            raise ValueError(f"--torque-noise must be >= 0, got {args.torque_noise}")
        d["torque_noise_std"] = args.torque_noise
    if getattr(args, "push", None):
        d["push_force"] = tuple(args.push)
    return d


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="run one closed-loop episode (default: SCP on the whiteboard with the iiwa14)",
        description="Run one episode: plant at 1 kHz, controller every tick, policy every 8 steps at 10 Hz. "
                    "Writes DIR/results.json (one record, as eval), DIR/log.npz (run log) and DIR/replay.html "
                    "(self-contained Meshcat replay). --viz opens a live Meshcat view at a decimated rate.")
    p.add_argument("--task", default="whiteboard", help="task name in tasks/ or task YAML (default whiteboard)")
    p.add_argument("--robot", default="iiwa14", help="robot name, robot YAML or URDF (default iiwa14)")
    p.add_argument("--ee-frame", default=None, help="flange frame (for a bare URDF robot)")
    p.add_argument("--method", default="scp", choices=METHOD_CHOICES, help="execution method (default scp)")
    p.add_argument("--checkpoint", default=None,
                   help="policy checkpoint (default: checkpoints/<task>-<robot>.pt)")
    p.add_argument("--demos", default=None,
                   help="demonstration dataset to fit SCP's surface model when none is stored beside the checkpoint")
    p.add_argument("--seed", type=int, default=0, help="episode seed: stain layout, noise, sampling (default 0)")
    p.add_argument("--time-budget", type=_float, default=None, help="episode time budget s (default: the task's)")
    p.add_argument("--latency", type=_latency, default="measured",
                   help="inference latency accounted in simulated time: 'measured' (default) or seconds")
    p.add_argument("--out", default=None, help="run directory (default runs/<task>-<robot>-<method>-<time>)")
    p.add_argument("--viz", action="store_true", help="live Meshcat view (decimated; never slows the loop)")
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.add_argument("--from-eval", default=None, metavar="DIR",
                   help="re-run one trial of the evaluation in DIR (with --trial G K): its task, robot, method, "
                        "checkpoint, seed, latency, budget, disturbances, method and controller options, contact "
                        "frame, inference steps and action horizon from DIR/spec.json (--method-option and "
                        "--controller-option add to them, --contact-frame, --inference-steps and --action-horizon "
                        "replace theirs)")
    p.add_argument("--trial", type=int, nargs=2, default=None, metavar=("G", "K"),
                   help="with --from-eval: group G, trial K (the stain layout and episode seed of that trial)")
    p.add_argument("--current-config", action="store_true",
                   help="with --from-eval: play the controller and method configuration the task file and "
                        "defaults give now (default: restore the one DIR/resolved.json records, setting by setting)")
    _add_method_options(p)
    _add_policy_options(p)
    _add_world_options(p)
    _add_loop_options(p)
    p.set_defaults(func=_run)

    d = sub.add_parser(
        "demo", help="one SCP episode on the windscreen with the committed checkpoint (what `make demo` runs)",
        description="Runs SCP on the windscreen task with the iiwa14 and checkpoints/windscreen-iiwa14.pt, prints "
                    "the metrics and where the run directory and the Meshcat replay are. Without a committed "
                    "checkpoint it runs the scripted operator instead and says so.")
    d.add_argument("--task", default="windscreen", help="task (default windscreen)")
    d.add_argument("--robot", default="iiwa14", help="robot (default iiwa14)")
    d.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    d.add_argument("--out", default=None, help="run directory (default runs/demo-<time>)")
    d.add_argument("--time-budget", type=_float, default=None, help="episode time budget s (default: the task's)")
    d.add_argument("--viz", action="store_true", help="live Meshcat view")
    d.add_argument("--latency", type=_latency, default=DEMO_LATENCY,
                   help=f"inference latency accounted in simulated time, s, or 'measured' (default {DEMO_LATENCY}: "
                        "the episode does not depend on the machine's speed or load)")
    d.set_defaults(func=_demo)

    r = sub.add_parser(
        "report", help="paper-style tables (markdown) and figures (PNG) from evaluation directories",
        description="Reads DIR/results.json (and DIR/logs/*.npz for the curves) of every evaluation directory "
                    "below the given ones and writes REPORT/report.md, REPORT/table_<task>.md and PNG figures: SAE "
                    "position/orientation, acceleration profiles and curvature (mean +- std over 10 trajectories).")
    r.add_argument("--results", nargs="+", required=True, help="evaluation directories (searched recursively)")
    r.add_argument("--out", default="results", help="report directory (default results/)")
    r.set_defaults(func=_report)

    c = sub.add_parser(
        "compare", help="two evaluations of the same trials, trial by trial",
        description="Compares evaluation directory B against A (same task, robot, seed and time budget, so trial "
                    "K of group G is the same trial in both): how many trials are identical and how many "
                    "changed, the successes B gained and lost (with an exact sign test), cells left and unsafe "
                    "events, and which spec.json settings differ. Two task files that differ only in their "
                    "controller: and scp: sections (read from the current directory) count as the same task. "
                    "Runs with other time budgets are compared at a budget both ran (--budget S).")
    c.add_argument("a", help="evaluation directory A (the reference)")
    c.add_argument("b", help="evaluation directory B")
    c.add_argument("more", nargs="*", metavar="C",
                   help="more evaluation directories of the same trials: each is compared against A, and "
                        "the successes of all are laid over each other (trials cleaned by none, one, ... all "
                        "of them; the trials each one alone cleaned)")
    c.add_argument("--budget", type=_float, default=None, metavar="S",
                   help="take every trial as it stood S s into it (at most each run's time budget; the budgets "
                        "may then differ): what a run with budget S gives at a fixed latency; the cells left of "
                        "a trial that ran on past S come from its saved run log")
    c.add_argument("--json", action="store_true", help="print one JSON object instead")
    c.set_defaults(func=_compare)

    rb = sub.add_parser(
        "robustness", help="each method's trials in each world (as demonstrated, moved, noise, push), per task",
        description="Reads the evaluation directories at or below the given ones (spec.json, trials.jsonl) and "
                    "prints, per task, a table with one row per world (the spec's disturbances) and one column per "
                    "method variant (method with its method and controller options): trials cleaned, trials "
                    "with an unsafe event and stained cells left, all on the trials every evaluation of the task "
                    "holds, and for a disturbed row the trials gained and lost against the same column as "
                    "demonstrated with an exact sign test.")
    rb.add_argument("dirs", nargs="+", metavar="DIR", help="evaluation directories (searched recursively)")
    rb.add_argument("--out", default=None, help="also write the markdown to this file")
    rb.add_argument("--json", action="store_true", help="print one JSON object instead of markdown")
    rb.set_defaults(func=_robustness)

    pr = sub.add_parser(
        "prior", help="fit SCP's surface model and force reference from demonstrations, beside a checkpoint",
        description="Fits the surface encoding S(u, v) and the orientation prior on the in-contact tool poses of "
                    "a demonstration dataset, takes the median normal force as SCP's force reference, and writes "
                    "<checkpoint stem>.surface.npz and <checkpoint stem>.prior.json (what `run`/`eval` load).")
    pr.add_argument("--demos", required=True, help="demonstration dataset (zarr)")
    pr.add_argument("--checkpoint", required=True, help="policy checkpoint path the prior belongs to")
    pr.add_argument("--max-points", type=int, default=6000, help="contact samples used (default 6000)")
    pr.set_defaults(func=_prior)

    _extend_eval(sub)


def _prior(args: argparse.Namespace) -> int:
    import numpy as np

    from scp_wbc.methods.demo_prior import contact_data, fit_demo_prior

    prior = fit_demo_prior(args.demos, max_points=args.max_points)
    s_path, j_path = prior.save(Path(args.checkpoint).with_suffix(""))
    from scp_wbc import quaternion as qt

    p, q, _ = contact_data(args.demos, max_points=2000, seed=1)
    pr = prior.surface.project(p)
    d = np.abs(pr.distance)
    axis = -qt.quat_to_matrix(q)[:, :, 2]
    ang = np.degrees(np.arccos(np.clip(np.sum(axis * pr.normal, axis=1), -1.0, 1.0)))
    print(f"surface model from {prior.n_points} contact samples: RMS residual {1e3 * float(np.sqrt(np.mean(d**2))):.2f} mm, "
          f"angle between S's normal and the demonstrated tool axis: median {float(np.median(ang)):.1f} deg, "
          f"95th percentile {float(np.percentile(ang, 95)):.1f} deg (a tilted blade adds its tilt); "
          f"force reference {prior.force_ref:.2f} N -> {s_path}, {j_path}")
    return 0


# ---------------------------------------------------------------------------------------------- run
def _run_dir(out: str | None, stem: str) -> Path:
    if out:
        return Path(out)
    return Path("runs") / f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"


def _play(task: str, robot: str, method: str, *, checkpoint: str | None, demos: str | None, seed: int,
          time_budget: float | None, latency: Any, out: Path, viz: bool, replay: bool, ee_frame: str | None,
          disturbances: dict[str, Any], method_options: list[str] | None = None, layout: Any = None,
          extra_meta: dict[str, Any] | None = None, contact_frame: str = "tool",
          controller_options: list[str] | None = None,
          inference_steps: int | None = None,
          action_horizon: int | None = None) -> tuple[dict[str, Any], Any, Any]:
    from scp_wbc import __version__, numerics
    from scp_wbc.control.config import CONTROLLER_DEFAULTS
    from scp_wbc.eval.commands import results_record
    from scp_wbc.eval.episode import load_setup, run_trial
    from scp_wbc.eval.loop_viewer import LoopViewer
    from scp_wbc.eval.metrics import aggregate, trial_metrics
    from scp_wbc.eval.runner import Disturbances, LoopConfig
    from scp_wbc.methods.primitive import PRIMITIVE_DEFAULTS

    setup = load_setup(task, robot, method, checkpoint=checkpoint, demos=demos, ee_frame=ee_frame,
                       method_options=method_options or (), inference_steps=inference_steps,
                       action_horizon=action_horizon)
    inference_steps, action_horizon = setup.inference_steps, setup.action_horizon  # defaults by name: None
    out.mkdir(parents=True, exist_ok=True)
    viewer = None
    if viz or replay:
        viewer = LoopViewer(live=viz, replay=(out / "replay.html") if replay else None,
                            on_url=lambda url: print(f"live view: {url}", flush=True))
    loop = LoopConfig(time_budget=time_budget, latency=latency, contact_frame=contact_frame,
                      controller_options=list(controller_options or []),
                      action_horizon=action_horizon or LoopConfig.action_horizon)
    try:
        log, res = run_trial(setup, seed=seed, layout=layout, loop=loop, disturbances=Disturbances(**disturbances),
                             viewer=viewer, extra_meta=extra_meta)
    finally:
        if viewer is not None:
            viewer.close()
    log.save(out / "log.npz")
    m = trial_metrics(log)
    summary = aggregate([[m]])
    config = {"checkpoint": str(setup.checkpoint) if setup.checkpoint else None, "time_budget": res.time_budget,
              "latency": latency, "disturbances": disturbances, "method_options": list(method_options or []),
              "contact_frame": contact_frame, "controller_options": list(controller_options or []),
              "controller_defaults": CONTROLLER_DEFAULTS, "primitive_defaults": PRIMITIVE_DEFAULTS,
              "inference_steps": inference_steps, "action_horizon": action_horizon, "runner": "closed_loop",
              "rtf": res.rtf,
              "ended": res.ended, "timing": res.timing, "numerics": numerics.report()}
    rec = results_record(task, robot, method, summary, seed, config)
    rec["version"] = __version__
    (out / "results.json").write_text(json.dumps([rec], indent=2, default=float))
    return rec, m, res


def _print_metrics(rec: dict[str, Any], m: Any, res: Any, out: Path, replay: bool) -> None:
    ok = "yes" if m.success else "no"
    left = res.log.stains_remaining[-1] if res.log.stains_remaining else "?"
    print(f"{rec['task']}/{rec['robot']}/{rec['method']}: success {ok} (ended: {res.ended} after {res.sim_time:.1f} s, "
          f"{left} stain cells left of {res.stains.n_initial}), wipes/cell {_f(m.wipe_times)}, "
          f"SAE {_f(m.sae_pos_mm)} mm / {_f(m.sae_ori_deg)} deg, peak acc {_f(m.peak_acc)} m/s^2, "
          f"peak force {_f(m.peak_force)} N, unsafe events {m.unsafe_events}")
    if res.residue:
        shown = ", ".join(f"{v['camera']} {v['in_crop']} px" for v in res.residue)
        print(f"the stain left, as the policy's cameras showed it at the end (inside its crop): {shown}")
    pol = res.timing.get("policy")
    extra = f", policy {pol['mean_ms']:.0f} ms/inference" if pol else ""
    print(f"real-time factor {res.rtf:.2f}{extra}")
    print(f"run directory: {out}  (results.json, log.npz{', replay.html' if replay else ''})")
    if replay:
        print(f"replay: {out / 'replay.html'}")


def _f(v: Any) -> str:
    return "n/a" if v is None or (isinstance(v, float) and v != v) else f"{v:.2f}"


def _run(args: argparse.Namespace) -> int:
    from scp_wbc.eval.episode import MissingCheckpointError

    if args.from_eval is not None or args.trial is not None or args.current_config:
        return _rerun_trial(args)
    out = _run_dir(args.out, f"{Path(args.task).stem}-{Path(args.robot).stem}-{args.method}")
    try:
        rec, m, res = _play(args.task, args.robot, args.method, checkpoint=args.checkpoint, demos=args.demos,
                            seed=args.seed, time_budget=args.time_budget, latency=args.latency, out=out,
                            viz=args.viz, replay=not args.no_replay, ee_frame=args.ee_frame,
                            disturbances=_disturbances(args), method_options=args.method_option,
                            contact_frame=args.contact_frame or "tool", controller_options=args.controller_option,
                            inference_steps=args.inference_steps, action_horizon=args.action_horizon)
    except MissingCheckpointError as exc:
        print(f"scp-wbc run: {exc}", file=sys.stderr)
        return 2
    _print_metrics(rec, m, res, out, not args.no_replay)
    return 0


#: ``run`` options an evaluation's spec.json fixes (with their parser defaults).
_SPEC_FIXED = {"task": "whiteboard", "robot": "iiwa14", "ee_frame": None, "method": "scp", "checkpoint": None,
               "demos": None, "seed": 0, "time_budget": None, "latency": "measured",
               "surface_offset_mm": 0.0, "surface_tilt_deg": 0.0, "torque_noise": 0.0, "push": None}


def _rerun_trial(args: argparse.Namespace) -> int:
    """``run --from-eval DIR --trial G K``: play trial K of group G of an evaluation again, with its
    layout, seed and recorded configuration (``resolved.json``; ``--current-config``: today's), and say
    whether the outcome matches the evaluation's record of it.
    ``--method-option KEY=VALUE`` is applied on top of the evaluation's options: the same trial
    with one setting changed."""
    from scp_wbc.eval.episode import MissingCheckpointError
    from scp_wbc.eval.loop_eval import (RESOLVED_FILE, TrialNotFoundError, resolved_changes, resolved_method,
                                        trial_replay)

    if args.from_eval is None or args.trial is None:
        print("scp-wbc run: --from-eval DIR and --trial G K go together (and --current-config with them)",
              file=sys.stderr)
        return 2
    given = [k for k, v in _SPEC_FIXED.items() if getattr(args, k) != v]
    if given:
        print(f"scp-wbc run: --from-eval takes {', '.join('--' + k.replace('_', '-') for k in given)} from "
              f"{Path(args.from_eval) / 'spec.json'}; leave them out", file=sys.stderr)
        return 2
    g, k = args.trial
    record = Path(args.from_eval) / RESOLVED_FILE
    try:  # the task file named by the spec may have been edited since the evaluation ran
        rp = trial_replay(args.from_eval, g, k, restore=not args.current_config)
        spec, back = rp.spec, rp.restored
        drift = back.sections if back is not None else resolved_changes(
            record, {"controller": rp.controller(),
                     "method": resolved_method(spec.task, spec.method, spec.effective_method_options())},
            spec.method) or []
    except (TrialNotFoundError, FileNotFoundError, ValueError) as exc:
        print(f"scp-wbc run: {exc}", file=sys.stderr)
        return 2
    todays = [f"today's {d} configuration" for d in drift]
    if drift:
        said = (f"note: the task file and defaults now give another {' and '.join(drift)} configuration than "
                f"{record} records")
        if back is None:
            print(f"{said}; this re-run plays today's (--current-config)", flush=True)
        else:
            todays = [f"today's {key}" for key in back.unrestored]
            opts = ([f"--controller-option {o}" for o in back.controller_options]
                    + [f"--method-option {o}" for o in back.method_options])
            kept = f"; left at today's value: {', '.join(back.unrestored)}" if back.unrestored else ""
            print(f"{said}; this re-run restores the recorded settings ({' '.join(opts) or 'none'}){kept}", flush=True)
    added = list(args.method_option)
    contact_frame = args.contact_frame or spec.contact_frame
    controller_options = spec.effective_controller_options() + list(args.controller_option)
    steps = spec.inference_steps if args.inference_steps is None else args.inference_steps
    horizon = spec.action_horizon if args.action_horizon is None else args.action_horizon
    if spec.method in LEARNED and (steps is not None or horizon is not None):
        from scp_wbc.eval.episode import check_policy_settings, resolve_checkpoint

        try:  # a default asked by name is the default: no change
            steps, horizon = check_policy_settings(
                spec.method, resolve_checkpoint(spec.task, spec.robot, spec.checkpoint), steps, horizon)
        except MissingCheckpointError as exc:
            print(f"scp-wbc run: {exc}", file=sys.stderr)
            return 2
    changed = (added + ([f"--contact-frame {contact_frame}"] if contact_frame != spec.contact_frame else [])
               + [f"--controller-option {o}" for o in args.controller_option]
               + ([f"--inference-steps {args.inference_steps}"] if steps != spec.inference_steps else [])
               + ([f"--action-horizon {args.action_horizon}"] if horizon != spec.action_horizon else [])
               + todays)
    out = _run_dir(args.out, f"{Path(spec.task).stem}-{Path(spec.robot).stem}-{spec.method}-g{g}t{k}")
    print(f"re-running group {g} trial {k} of {args.from_eval} ({spec.method} on {Path(spec.task).stem}, "
          f"episode seed {rp.seed}, latency {spec.latency}"
          f"{', with ' + ' '.join(changed) if changed else ''})", flush=True)
    try:
        rec, m, res = _play(spec.task, spec.robot, spec.method, checkpoint=spec.checkpoint, demos=spec.demos,
                            seed=rp.seed, time_budget=spec.time_budget, latency=spec.latency, out=out,
                            viz=args.viz, replay=not args.no_replay, ee_frame=spec.ee_frame,
                            disturbances=dict(spec.disturbances), method_options=spec.effective_method_options() + added,
                            layout=rp.layout, extra_meta={"group": g, "trial": k, "from_eval": str(args.from_eval)},
                            contact_frame=contact_frame, controller_options=controller_options,
                            inference_steps=steps, action_horizon=horizon)
    except MissingCheckpointError as exc:
        print(f"scp-wbc run: {exc}", file=sys.stderr)
        return 2
    _print_metrics(rec, m, res, out, not args.no_replay)
    if rp.record is not None and changed:
        print(f"the evaluation's record of this trial (without {' '.join(changed)}): success "
              f"{bool(rp.record.get('success'))}, {rp.record.get('cells_left')} cells left, ended at "
              f"{rp.record.get('sim_time')} s")
    elif rp.record is not None:
        old = (bool(rp.record.get("success")), rp.record.get("cells_left"), rp.record.get("sim_time"))
        new = (bool(m.success), m.cells_left, res.sim_time)
        if old[:2] == new[:2] and old[2] is not None and abs(float(old[2]) - new[2]) < 1e-6:
            print("same outcome as the evaluation's record of this trial (success, cells left, end time)")
        else:
            why = (" (latency 'measured': the inference time enters simulated time, so runs differ; evaluate "
                   "with --latency SECONDS to make trials repeatable)" if spec.latency == "measured" else "")
            print(f"differs from the evaluation's record of this trial: success {old[0]}, {old[1]} cells left, "
                  f"ended at {old[2]} s{why}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from scp_wbc.eval.episode import resolve_checkpoint, MissingCheckpointError

    method = "scp"
    try:
        resolve_checkpoint(args.task, args.robot, None)
    except MissingCheckpointError as exc:
        method = "expert"
        print(f"no committed checkpoint yet ({exc}); running the scripted operator instead", flush=True)
    out = _run_dir(args.out, "demo")
    lat = args.latency if args.latency == "measured" else f"{args.latency:g} s"
    print(f"demo: {method} on {args.task} with the {args.robot} (seed {args.seed}, inference latency {lat})",
          flush=True)
    rec, m, res = _play(args.task, args.robot, method, checkpoint=None, demos=None, seed=args.seed,
                        time_budget=args.time_budget, latency=args.latency, out=out, viz=args.viz, replay=True,
                        ee_frame=None, disturbances={})
    _print_metrics(rec, m, res, out, True)
    return 0


# ---------------------------------------------------------------------------------------------- report
def _compare(args: argparse.Namespace) -> int:
    from scp_wbc.eval.compare import compare_evaluations, format_comparison, format_overlap, success_overlap

    others = [args.b, *args.more]
    cs = [compare_evaluations(args.a, b, args.budget) for b in others]
    if not args.more:
        print(json.dumps(cs[0].to_dict()) if args.json else format_comparison(cs[0], args.a, args.b))
        return 0
    dirs = [args.a, *others]
    o = success_overlap(dirs, args.budget)
    if args.json:
        print(json.dumps({"comparisons": [c.to_dict() for c in cs], "overlap": o.to_dict()}))
        return 0
    print("\n\n".join(format_comparison(c, args.a, b) for c, b in zip(cs, others)))
    print()
    print(format_overlap(o, dirs))
    return 0


def _robustness(args: argparse.Namespace) -> int:
    from scp_wbc.eval.robustness import find_evaluations, robustness_markdown, robustness_matrices

    matrices = robustness_matrices(find_evaluations(args.dirs))
    md = robustness_markdown(matrices)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(md)
    print(json.dumps({"tasks": [m.to_dict() for m in matrices]}) if args.json else md)
    return 0


def _report(args: argparse.Namespace) -> int:
    from scp_wbc.eval.report import write_report

    paths = write_report([Path(p) for p in args.results], Path(args.out))
    for p in paths:
        print(p)
    return 0


# ---------------------------------------------------------------------------------------------- eval
def _extend_eval(sub: argparse._SubParsersAction) -> None:
    """Add the closed-loop methods and their options to ``scp-wbc eval`` when it exists."""
    p = sub.choices.get("eval") if hasattr(sub, "choices") else None
    if p is None:
        return
    p.add_argument("--checkpoint", default=None,
                   help="policy checkpoint for scp/dp/mdp/acp (default: checkpoints/<task>-<robot>.pt)")
    p.add_argument("--demos", default=None, help="demonstrations for SCP's surface model if not beside the checkpoint")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (closed-loop runner)")
    p.add_argument("--latency", type=_latency, default="measured",
                   help="inference latency in simulated time: 'measured' (default) or seconds")
    p.add_argument("--closed-loop", action="store_true",
                   help="run the expert under the closed-loop runner too (learned methods always are)")
    _add_method_options(p)
    _add_policy_options(p)
    _add_world_options(p)
    _add_loop_options(p)
    original = p.get_default("func")
    p.epilog = ("Methods: expert (scripted operator), scp, dp, mdp, acp (the learned policy under the "
                "closed-loop runner; see scp-wbc run).")

    def _eval(args: argparse.Namespace) -> int:
        if (args.method in LEARNED or args.closed_loop or _disturbances(args) or args.method_option
                or args.contact_frame is not None or args.controller_option or args.inference_steps is not None
                or args.action_horizon is not None):
            return _eval_closed_loop(args)
        return original(args)

    p.set_defaults(func=_eval)


def _eval_closed_loop(args: argparse.Namespace) -> int:
    from scp_wbc.eval.loop_eval import EvalSpec, evaluate

    if args.method not in METHOD_CHOICES:
        raise ValueError(f"unknown method {args.method!r}; known: {', '.join(METHOD_CHOICES)}")
    if args.groups < 1 or args.trials < 1 or args.workers < 1:
        raise ValueError(f"--groups, --trials and --workers must be >= 1 (got {args.groups}, {args.trials}, "
                         f"{args.workers})")
    spec = EvalSpec(task=args.task, robot=args.robot, method=args.method, groups=args.groups, trials=args.trials,
                    seed=args.seed, checkpoint=args.checkpoint, demos=args.demos, ee_frame=args.ee_frame,
                    time_budget=args.time_budget, latency=args.latency, workers=args.workers,
                    save_all_logs=bool(args.save_logs), disturbances=_disturbances(args),
                    method_options=list(args.method_option), contact_frame=args.contact_frame or "tool",
                    controller_options=list(args.controller_option), inference_steps=args.inference_steps,
                    action_horizon=args.action_horizon)
    from scp_wbc.eval.episode import MissingCheckpointError

    try:
        rec = evaluate(spec, args.out, progress=not args.no_progress)
    except MissingCheckpointError as exc:
        print(f"scp-wbc eval: {exc}", file=sys.stderr)
        return 2
    print(f"{rec['task']}/{rec['robot']}/{rec['method']}: success {rec['success_mean']:.2f} +- "
          f"{rec['success_std']:.2f} over {rec.get('groups')} groups x {args.trials}, AWT {_f(rec['awt'])}, "
          f"SAE {_f(rec['sae_pos_mm'])} mm / {_f(rec['sae_ori_deg'])} deg, peak acc {_f(rec['peak_acc'])} "
          f"(median {_f(rec.get('peak_acc_median'))}), unsafe {rec['unsafe_events']} "
          f"-> {Path(args.out) / 'results.json'}")
    return 0
