# Two commands do everything on a fresh machine:
#   make reproduce   set up .venv and regenerate the paper's studies (REPORT.md in reproduction/)
#   make test        set up .venv (with the test tools) and run lint, format check, type check
#                    and the tests
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# Stable-Baselines3 (a test-only dependency) pulls torch: the CPU build first, pinned, so that
# pip never downloads a multi-GB CUDA build.
TORCH  ?= torch==2.13.0

.PHONY: venv venv-test test lint typecheck reproduce firmware firmware-test simavr firmware-in-loop bench fuzz clean \
	venv-tune tuned-configs

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

venv: $(BIN)/activate
	$(BIN)/pip install --quiet -e .

venv-test: $(BIN)/activate
	$(BIN)/pip install --quiet $(TORCH)
	$(BIN)/pip install --quiet -e '.[test,sb3,tensorboard,tune,ray]'

lint: venv-test
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# mypy over the package: a baseline everywhere, strict on the learning core ([tool.mypy])
typecheck: venv-test
	$(BIN)/python -m mypy src/airsled

test: lint typecheck
	$(BIN)/python -m pytest -q

reproduce: venv
	$(BIN)/airsled reproduce --out reproduction --overwrite

firmware:
	bash firmware/build.sh

firmware-test:
	$(MAKE) -C firmware/tests test

simavr:
	$(MAKE) -C sim/simavr

firmware-in-loop: venv-test
	$(BIN)/python -m pytest -q tests/test_firmware_in_loop.py

bench: venv
	$(BIN)/python benchmarks/bench_core.py

# A longer campaign of the CLI fuzzer (tests/test_fuzz_cli.py): FUZZ_EXAMPLES per command
FUZZ_EXAMPLES ?= 500
fuzz: venv-test
	AIRSLED_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(BIN)/python -m pytest -q tests/test_fuzz_cli.py \
		--hypothesis-show-statistics

# configs/tuned-ideal.toml and configs/tuned-realistic.toml (docs/tuning.md): one study per
# variant and model, each reported on the held-out seeds 100-109, then the variant whose study
# found the best in-search value is shipped. TUNE_TRIALS trials per study on the search seeds
# TUNE_SEEDS (the shipped configs: 100 trials, seeds 0-19). The realistic model's objective is
# the paper's own max avg. reward (the mean over seeds, --aggregate mean).
TUNE_TRIALS ?= 100
TUNE_SEEDS  ?= 0-19
# `make tuned-configs TUNE_TRIALS=0 TUNE_FRESH=` reports the existing studies again, no trials
TUNE_FRESH  ?= --overwrite
TUNE_DIR    ?= tuning
NINE        := a2c:base a2c:offpac a2c:er a2c-lambda:base a2c-lambda:offpac a2c-lambda:er \
               ppo:base ppo:offpac ppo:er

venv-tune: venv
	$(BIN)/pip install --quiet -e '.[tune]'

tuned-configs: venv-tune
	@set -e; for av in $(NINE); do a=$${av%:*}; v=$${av#*:}; \
	  $(BIN)/airsled tune --model ideal --objective control --algo $$a --variant $$v \
	    --seeds $(TUNE_SEEDS) --trials $(TUNE_TRIALS) --study ideal-$$a-$$v \
	    --out $(TUNE_DIR)/ideal/$$a-$$v $(TUNE_FRESH); \
	  $(BIN)/airsled tune --model realistic --selection deterministic --alpha 0.001 \
	    --objective max-avg --aggregate mean --algo $$a --variant $$v --seeds $(TUNE_SEEDS) \
	    --trials $(TUNE_TRIALS) --study realistic-$$a-$$v --out $(TUNE_DIR)/realistic/$$a-$$v \
	    $(TUNE_FRESH); \
	done
	$(BIN)/python -m airsled.tune.summary $(TUNE_DIR)/ideal --config-out configs/tuned-ideal.toml \
	  --markdown $(TUNE_DIR)/ideal/SUMMARY.md
	$(BIN)/python -m airsled.tune.summary $(TUNE_DIR)/realistic \
	  --config-out configs/tuned-realistic.toml --markdown $(TUNE_DIR)/realistic/SUMMARY.md

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache firmware/build sim/simavr/build
