# Two commands set a fresh machine up: `make run` (default scenario end to end) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# torch is installed on its own first. torch==2.13.0 is a local CPU wheel on the project's machines;
# elsewhere a CPU-only machine can use: make TORCH_INSTALL="torch --index-url https://download.pytorch.org/whl/cpu"
TORCH_INSTALL ?= torch==2.13.0

.PHONY: run test results benchmark clean

$(VENV)/.installed: pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH_INSTALL)
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

run: $(VENV)/.installed
	$(PY) -m hsuav_torch.run $(ARGS)

test: $(VENV)/.installed
	$(PY) -m pytest $(PYTEST_ARGS)

# `make results`: every table and figure of docs/results.md,
# from the package: Hydra sweeps (local_parallel launcher), then compare per study into $(RESULTS_DOCS)/<study>/.
# About 1 h on the 2-core machine. A smoke test of the pipeline: make results RESULTS_BATCH=2 RESULTS_DURATION=0.1
# RESULTS_RUNS=/tmp/r RESULTS_DOCS=/tmp/d RESULTS_FIGURES=/tmp/f (RESULTS_DURATION empty: each study's own duration,
# 20 s or the scenario's). Tables go to $(RESULTS_DOCS)/<study>/, figures to $(RESULTS_FIGURES)/<scenario>/.
RESULTS_RUNS ?= runs/results
RESULTS_DOCS ?= docs/results
RESULTS_FIGURES ?= docs/figures
RESULTS_BATCH ?= 32
RESULTS_DURATION ?=
D20 := sim.duration=$(or $(RESULTS_DURATION),20)
DSCEN := $(if $(RESULTS_DURATION),sim.duration=$(RESULTS_DURATION))
RUN := $(PY) -m hsuav_torch.run
SWEEP := $(RUN) -m hydra/launcher=local_parallel logger=none '+grid.seed=[0,1,2]' sim.batch_size=$(RESULTS_BATCH)
COMPARE := $(PY) -m hsuav_torch.compare
# $(call approximators,<study>,<overrides>): none, and bias, rbf, rbf_full, mlp adapting and frozen (ablation=
# no_adaptation), compared against the adaptive bias and against the same approximator frozen.
define approximators
	$(SWEEP) $(2) approximator=none ablation=none hydra.sweep.dir=$(RESULTS_RUNS)/$(1)
	$(SWEEP) $(2) approximator=bias,rbf,rbf_full,mlp ablation=none,no_adaptation hydra.sweep.dir=$(RESULTS_RUNS)/$(1)/adaptive
	$(COMPARE) $(RESULTS_RUNS)/$(1) --by approximator ablation --baseline approximator=bias --out $(RESULTS_DOCS)/$(1)/vs_bias
	$(COMPARE) $(RESULTS_RUNS)/$(1) --by approximator ablation --baseline ablation=no_adaptation \
	    --out $(RESULTS_DOCS)/$(1)/vs_frozen
endef

results: $(VENV)/.installed
	# 1. the multipliers family on the default manoeuvre: every approximator, adapting and frozen
	$(call approximators,moderate_manoeuvre,uncertainty=moderate $(D20))
	# 2. the structured family on the envelope scenario (take-off vehicle), the same approximators
	$(call approximators,structured_envelope,experiment=envelope $(DSCEN))
	# 3. every ablation of the MLP controller, moderate family, manoeuvre
	$(SWEEP) uncertainty=moderate $(D20) approximator=mlp \
	    ablation=none,no_robust,no_sigma,e_mod,slow_filters,normalized,freeze_on_saturation,euler \
	    hydra.sweep.dir=$(RESULTS_RUNS)/ablations
	$(COMPARE) $(RESULTS_RUNS)/ablations --by ablation --baseline ablation=none --out $(RESULTS_DOCS)/ablations
	# 4. the step-3 adaptation gain, where adaptation turns unstable: one batched grid, seed 0
	$(RUN) logger=none uncertainty=moderate $(D20) sim.batch_size=$(RESULTS_BATCH) approximator=mlp \
	    '+grid.approximator.loop3.gamma_w=[1,3,10,30,100,300]' hydra.run.dir=$(RESULTS_RUNS)/gamma3
	$(COMPARE) $(RESULTS_RUNS)/gamma3 --by approximator.loop3.gamma_w --baseline approximator.loop3.gamma_w=10 \
	    --out $(RESULTS_DOCS)/gamma3
	# 5. N1 (step 1's approximator) on and off in flight-path mode, the gamma ramp
	$(SWEEP) uncertainty=moderate scenario=paper $(DSCEN) approximator=mlp approximator.loop1.kind=mlp,none \
	    hydra.sweep.dir=$(RESULTS_RUNS)/n1
	$(COMPARE) $(RESULTS_RUNS)/n1 --by approximator.loop1.kind --baseline approximator.loop1.kind=none \
	    --out $(RESULTS_DOCS)/n1
	# 6. the faults of conf/faults, nominal DSC against the MLP, seed 0, paired against none
	$(RUN) -m hydra/launcher=local_parallel logger=none seed=0 sim.batch_size=$(RESULTS_BATCH) uncertainty=moderate \
	    $(D20) approximator=none,mlp \
	    faults=none,loe30_left,loe50_left,loe50_rudder,bias_right,stuck_rudder,sensor,gust \
	    hydra.sweep.dir=$(RESULTS_RUNS)/faults
	$(COMPARE) $(RESULTS_RUNS)/faults --by faults approximator --baseline approximator=none \
	    --out $(RESULTS_DOCS)/faults
	# 7. the trim envelope: the nominal delta_e(alpha), every preset's trimmable alpha, 64 moderate vehicles
	$(PY) -m hsuav_torch.analyze report=trim uncertainty=moderate samples=64 hydra.run.dir=$(RESULTS_RUNS)/trim
	mkdir -p $(RESULTS_DOCS)/trim && cp $(RESULTS_RUNS)/trim/trim.md $(RESULTS_RUNS)/trim/trim.json $(RESULTS_DOCS)/trim/
	# 8. Figs. 1-7 per scenario into $(RESULTS_FIGURES)/<scenario>/ with the run's metrics.json: paper (4 moderate
	# vehicles), turn (2), climb_turn (the nominal vehicle), envelope (4 structured take-off vehicles); env 0 drawn
	$(RUN) scenario=paper uncertainty=moderate sim.batch_size=4 $(DSCEN) logger.tensorboard=false \
	    hydra.run.dir=$(RESULTS_RUNS)/figures/paper
	$(RUN) scenario=turn uncertainty=moderate sim.batch_size=2 $(DSCEN) logger.tensorboard=false \
	    hydra.run.dir=$(RESULTS_RUNS)/figures/turn
	$(RUN) scenario=climb_turn sim.batch_size=1 $(DSCEN) logger.tensorboard=false \
	    hydra.run.dir=$(RESULTS_RUNS)/figures/climb_turn
	$(RUN) experiment=envelope sim.batch_size=4 $(DSCEN) logger.tensorboard=false \
	    hydra.run.dir=$(RESULTS_RUNS)/figures/envelope
	for s in paper turn climb_turn envelope; do rm -rf $(RESULTS_FIGURES)/$$s && mkdir -p $(RESULTS_FIGURES)/$$s && \
	    cp $(RESULTS_RUNS)/figures/$$s/figures/*.png $(RESULTS_RUNS)/figures/$$s/metrics.json $(RESULTS_FIGURES)/$$s/; done

# `make benchmark`: docs/benchmark.md and docs/figures/benchmark/ from the cases of conf/benchmark.yaml (hsuav-bench).
# Finished jobs under $(BENCH_RUNS) are kept: run again after an interruption, only the rest is flown. A smoke test:
# make benchmark BENCH_ARGS="seeds=[0,1] batch_size=1 duration_s=0.1" BENCH_RUNS=/tmp/b BENCH_DOCS=/tmp/b.md
BENCH_RUNS ?= runs/benchmark
BENCH_DOCS ?= docs/benchmark.md
BENCH_ARGS ?=
benchmark: $(VENV)/.installed
	$(PY) -m hsuav_torch.experiment.benchmark --out $(BENCH_RUNS) --docs $(BENCH_DOCS) $(BENCH_ARGS)

clean:
	rm -rf $(VENV) runs
