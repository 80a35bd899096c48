# scp-wbc: two commands do all the set-up.
#   make demo   create .venv if needed, install, run one SCP episode on the windscreen
#   make test   create .venv if needed, install, run the test-suite
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed

.PHONY: demo test venv bench eval clean-venv

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, from the CPU build (a plain resolve could pick a multi-GB CUDA build)
	$(PY) -m pip install --quiet -c constraints.txt torch
	$(PY) -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	OMP_NUM_THREADS=1 MUJOCO_GL=egl $(PY) -m pytest -q tests

demo: $(STAMP)
	OMP_NUM_THREADS=2 MUJOCO_GL=egl $(VENV)/bin/scp-wbc demo

bench: $(STAMP)
	for b in sim controller mapping dmp policy demos loop; do MUJOCO_GL=egl $(VENV)/bin/scp-wbc bench $$b; done

clean-venv:
	rm -rf $(VENV)

# ---------------------------------------------------------------------------------------------
# Committed checkpoints and results (heavy; hours on 2 CPU cores). The defaults are the values the
# committed files were made with: 200 demonstrations and three 5000-step training stages on the
# whiteboard, then a 5000-step fine-tune of those weights (fresh optimiser, lr 1.5e-4, noise of
# std 0.05 on the normalised proprioception), 100 demonstrations and 4000 steps on the other two
# tasks; on every task then 100 more demonstrations that start elsewhere with small stains
# (RECOVERY) and a 5000-step fine-tune on the first set and those (fresh optimiser, lr 5e-4; the
# whiteboard's with the proprioception noise again); on the free-form surface and the windscreen
# then 100 more drawn so on another seed (RECOVERY2) and one more such fine-tune on all 300.
# SCP's prior comes from each task's first dataset alone. EPISODES and STEPS, when given, apply to
# every task (EPISODES to the later sets too), and STEPS drops every fine-tune; the paper's protocol
# is EPISODES=200 GROUPS=5 TRIALS=20. STEPS may list stages ("5000 10000": each later one resumes
# the previous with its own cosine schedule). A task's sets are all recorded under the same
# controller options (ctl). Each stage runs on the torch thread count the committed file's stage
# ran on (th: one for the first free-form and windscreen stages, two for the rest), as runs on 1
# and 2 threads give other weights.
# The free-form policy sees the front camera beside the wrist one, the other two the side camera
# (the cpu preset's): the choice that did best in closed loop on each task (results/README.md).
# The committed datasets were recorded with the alignment task's target taken as still
# (normal_alignment.follow_reference=false) and no friction feed-forward
# (force.friction_compensation=0); the free-form and windscreen ones (100 episodes each) also
# before the singularity damping, the surface approach limit, the working range and the joint
# position limit's external torque existed (OLD_CONTROLLER). `make demos` records them so again:
# on one host, what the commit they were recorded at records, bit for bit in every low-dimensional
# array (results/README.md section 51). `make results` evaluates under today's controller
# defaults (results/README.md sections 23 and 25).
TASKS    ?= whiteboard freeform windscreen
EPISODES ?=
STEPS    ?=
GROUPS   ?= 5
TRIALS   ?= 3
METHODS  ?= expert scp dp mdp acp
# inference latency in simulated time: 'measured' (what the committed baseline rows used; the
# machine's speed and load then enter the results) or seconds (0.05: repeatable trials)
LATENCY  ?= measured
SCP      = OMP_NUM_THREADS=1 MUJOCO_GL=egl $(VENV)/bin/scp-wbc
OLD_CONTROLLER = --controller-option singularity.active=false --controller-option approach_limit.active=false \
  --controller-option limits.external_torque=false --controller-option limits.working_range=false
# each task's second set: 70 % of the episodes start above a point drawn over the stain region, each
# with 1 to 4 small stains (scp_wbc/expert/start.py; results/README.md sections 53, 56 and 57); the
# free-form surface's and the windscreen's third sets are drawn so too, on another seed (sections 59, 60)
SPREAD   = --start-spread 0.7 --stain-option 'blob_radius=[0.005, 0.02]' \
  --stain-option 'length=[0.02, 0.08]' --stain-option 'width=[0.008, 0.02]' --stain-option 'count=[1, 4]'
RECOVERY = --seed 3 $(SPREAD)
RECOVERY2 = --seed 4 $(SPREAD)

.PHONY: demos checkpoints results

demos: $(STAMP)
	EPISODES='$(EPISODES)'; for t in $(TASKS); do \
	  ctl="--controller-option normal_alignment.follow_reference=false --controller-option force.friction_compensation=0 \
	  $$(case $$t in whiteboard) ;; *) echo '$(OLD_CONTROLLER)';; esac)" && \
	  $(SCP) demos --task $$t --robot iiwa14 --episodes $${EPISODES:-$$(case $$t in whiteboard) echo 200;; *) echo 100;; esac)} \
	  --seed $$(case $$t in whiteboard) echo 0;; freeform) echo 1;; *) echo 2;; esac) \
	  $$ctl --workers 2 --out data/$$t-iiwa14.zarr || exit 1; \
	  srcs=data/$$t-iiwa14.zarr; for n in '' $$(case $$t in whiteboard) ;; *) echo 2;; esac); do \
	    case $$n in '') set -- $(RECOVERY);; 2) set -- $(RECOVERY2);; esac; \
	    $(SCP) demos --task $$t --robot iiwa14 --episodes $${EPISODES:-100} "$$@" \
	    $$ctl --workers 2 --out data/$$t-iiwa14-recovery$$n.zarr && srcs="$$srcs data/$$t-iiwa14-recovery$$n.zarr" && \
	    $(SCP) demos-merge $$srcs --out data/$$t-iiwa14-merged$$n.zarr || exit 1; done; done

checkpoints: $(STAMP)
	STEPS='$(STEPS)'; for t in $(TASKS); do \
	  cams=$$(case $$t in freeform) echo '[wrist, front]';; *) echo '[wrist, side]';; esac) && \
	  th=$$(case $$t in whiteboard) echo 2;; *) echo 1;; esac) && \
	  for s in $${STEPS:-$$(case $$t in whiteboard) echo 5000 10000 15000;; *) echo 4000;; esac)}; do $(SCP) train --data data/$$t-iiwa14.zarr --config cpu --seed 0 --steps $$s --resume \
	    --override train.ckpt_every=250 --override "encoder.cameras=$$cams" --threads $$th --out runs/train/$$t-iiwa14.pt \
	    || exit 1; done && \
	  src=runs/train/$$t-iiwa14.pt && if [ $$t = whiteboard ] && [ -z "$$STEPS" ]; then \
	    $(SCP) train --data data/$$t-iiwa14.zarr --config cpu --seed 0 --steps 5000 --resume --init-from $$src \
	    --override train.lr=1.5e-4 --override train.proprio_noise=0.05 --override train.ckpt_every=250 \
	    --override "encoder.cameras=$$cams" --threads 2 --out runs/train/$$t-iiwa14-ft.pt || exit 1; \
	    src=runs/train/$$t-iiwa14-ft.pt; fi && if [ -z "$$STEPS" ]; then \
	    for m in merged $$(case $$t in whiteboard) ;; *) echo merged2;; esac); do \
	    $(SCP) train --data data/$$t-iiwa14-$$m.zarr --config cpu --seed 0 --steps 5000 --resume --init-from $$src \
	    --override train.lr=5e-4 $$(case $$t in whiteboard) echo '--override train.proprio_noise=0.05';; esac) \
	    --override train.ckpt_every=250 --override "encoder.cameras=$$cams" \
	    --threads 2 --out runs/train/$$t-iiwa14-$$m.pt || exit 1; src=runs/train/$$t-iiwa14-$$m.pt; done; fi && \
	  $(PY) -c "from scp_wbc.policy.export import export_checkpoint as e; e('$$src', 'checkpoints/$$t-iiwa14.pt')" && \
	  $(SCP) prior --demos data/$$t-iiwa14.zarr --checkpoint checkpoints/$$t-iiwa14.pt; done

results: $(STAMP)
	for t in $(TASKS); do for m in $(METHODS); do \
	  $(SCP) eval --task $$t --method $$m --groups $(GROUPS) --trials $(TRIALS) --seed 0 --save-logs \
	    --closed-loop --workers 2 --latency $(LATENCY) --no-progress --out runs/eval/$$t/$$m; done; done
	$(SCP) report --results runs/eval --out results
