# hgbench: `make bench` runs the main job on the small default config, `make test` the tests.
# Everything it needs is installed by `make setup` (a project venv from requirements.txt).

SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
REQ_HASH := $(shell sha256sum requirements.txt | cut -c1-16)
STAMP := $(VENV)/.installed-$(REQ_HASH)
CONFIG ?= quick
JOBS ?= $(shell nproc)
MODEL ?= hgn
BUDGET ?= quick
DATASET ?= quick
BENCH ?= quick

# Build against the venv's Python (pyo3), its pip CMake (bundled HDF5) and its torch (tch).
export PYO3_PYTHON := $(abspath $(PY))
export CMAKE := $(abspath $(VENV)/bin/cmake)
export LIBTORCH_USE_PYTORCH := 1
export PATH := $(abspath $(VENV)/bin):$(PATH)
# Where the harness finds the Taichi solver and keeps its compiled kernels.
export HGBENCH_PYTHON_DIR := $(CURDIR)/generator/python
export HGBENCH_CACHE_DIR ?= $(CURDIR)/.cache/taichi
TARGET_DIR := $(or $(CARGO_TARGET_DIR),target)
HARNESS := $(TARGET_DIR)/release/harness

.PHONY: setup build lint fuzz dataset datasets test train bench figures bench-generator bench-physics bench-models gpu-check export check-lagrangebench check-gns check-taichi-elements help

help:
	@echo "make bench            the whole study on configs/bench/\$$BENCH.toml (default quick): results/\$$BENCH/REPORT.md"
	@echo "make figures          redraw results/\$$BENCH's figures and report from its saved results"
	@echo "make test             lints, then all tests (physics, files, errors, resumption)"
	@echo "make fuzz             the parsers and readers against random input, 50x make test's cases"
	@echo "make lint             rustfmt, clippy (warnings are errors) and ruff on the Python solver"
	@echo "make dataset          generate data/\$$CONFIG (default quick; CONFIG=paper for the paper's)"
	@echo "make train            train \$$MODEL (default hgn) on data/\$$DATASET with configs/train/\$$BUDGET.toml"
	@echo "make bench-generator  MPM CPU seconds per frame at ~3.6k and ~40k particles"
	@echo "make bench-physics    the solver's physics checks over 3 simulated seconds, as a table"
	@echo "make bench-models     HGN, HGN-small, GNS: inference/training ms, peak memory, GFLOP/s"
	@echo "make check-lagrangebench  LagrangeBench 0.2.0 trains its GNS on our export (its own venv, .venv-lb)"
	@echo "make check-gns         geoelements/gns trains on our npz export (its venv .venv-gns, GNS_DIR=its checkout)"
	@echo "make check-taichi-elements  Taichi Elements beside this solver on the same scenes (TE_DIR=its checkout)"
	@echo "make gpu-check        on a CUDA machine: the model benchmark and HGN training in f32 and bf16 (<10 min)"

setup: $(STAMP)

$(STAMP): requirements.txt
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	@rm -f $(VENV)/.installed-*
	@touch $@

build: setup
	cargo build --release

dataset: build
	$(HARNESS) dataset --config configs/dataset/$(CONFIG).toml --jobs $(JOBS)

# The two quick sets the model benchmark compares on (with and without obstacles).
datasets: build
	$(HARNESS) dataset --config configs/dataset/quick.toml --jobs $(JOBS)
	$(HARNESS) dataset --config configs/dataset/quick-no-obstacles.toml --jobs $(JOBS)

train: build
	$(HARNESS) train --config configs/model/$(MODEL).toml --budget configs/train/$(BUDGET).toml --dataset data/$(DATASET)

# Formatting and lints as checks: CI runs them through `make test`. `cargo fmt` / `ruff format`
# fix what they report.
lint: setup
	cargo fmt --all --check
	cargo clippy --release --workspace --all-targets -- -D warnings
	$(VENV)/bin/ruff check generator/python scripts
	$(VENV)/bin/ruff format --check generator/python scripts

# The property tests with 50x their cases (make test runs a few thousand).
fuzz: build
	HGBENCH_FUZZ_FACTOR=50 cargo test --release -p dataset -p models -p harness --test fuzz

# Ends with one "N passed, N failed" line over all test binaries (cargo's last line is often a
# crate with no tests).
test: build lint
	@set -o pipefail; cargo test --release --workspace --all-targets 2>&1 | tee $(TARGET_DIR)/test.log
	@awk '/^test result:/ { p += $$4; f += $$6 } END { printf "tests: %d passed, %d failed\n", p, f }' $(TARGET_DIR)/test.log

bench-generator: build
	$(HARNESS) bench generator --out results/bench

bench-physics: build
	$(HARNESS) bench physics --out results/bench

bench-models: datasets
	$(HARNESS) bench models --no-obstacles data/quick-no-obstacles --obstacles data/quick --out results/bench

# The CUDA path (issue 13): scripts/gpu-check.sh, results in results/gpu/.
gpu-check: datasets
	scripts/gpu-check.sh

# The main job: datasets, training, every measurement and the report (resumable: rerun it).
bench: build
	$(HARNESS) bench run --config configs/bench/$(BENCH).toml --jobs $(JOBS)

figures: build
	$(HARNESS) bench figures --results results/$(BENCH)

export: build
	$(HARNESS) export --dataset data/$(CONFIG) --out data/$(CONFIG)-lagrangebench

# Issue 16: LagrangeBench 0.2.0 trains its own GNS on our export, unmodified, a few steps, then
# runs its inference (scripts/lagrangebench_check.py). It gets a venv of its own, pinned in
# scripts/lagrangebench-requirements.txt, that borrows the project venv's torch, numpy and h5py
# through a .pth file: LagrangeBench pins torch 2.3.1+cpu, which only PyTorch's own index has.
# It declares Python <= 3.11, so 3.11.x needs --ignore-requires-python. Its set has 32 cells
# (configs/dataset/lagrangebench.toml: its neighbour list's memory goes with the cells of the
# box), and the radius is the quick export's 1.92 particle spacings.
LB_RADIUS := 0.03
LB_VENV := .venv-lb
LB_REQ := scripts/lagrangebench-requirements.txt
LB_STAMP := $(LB_VENV)/.installed-$(shell sha256sum $(LB_REQ) | cut -c1-16)
PURELIB := import sysconfig; print(sysconfig.get_paths()["purelib"])

$(LB_STAMP): $(LB_REQ) $(STAMP)
	@test -x $(LB_VENV)/bin/python || python3 -m venv $(LB_VENV)
	$(PY) -c '$(PURELIB)' > "$$($(LB_VENV)/bin/python -c '$(PURELIB)')/hgbench-project-venv.pth"
	$(LB_VENV)/bin/pip install --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
		--no-binary=wget --ignore-requires-python -r $(LB_REQ)
	@rm -f $(LB_VENV)/.installed-*
	@touch $@

check-lagrangebench: build $(LB_STAMP)
	$(HARNESS) dataset --config configs/dataset/lagrangebench.toml --jobs $(JOBS)
	$(HARNESS) export --dataset data/lagrangebench --out data/lagrangebench-lb --radius $(LB_RADIUS)
	$(LB_VENV)/bin/python scripts/lagrangebench_check.py data/lagrangebench-lb --out results/lagrangebench-check

# Issue 16: geoelements/gns (its train.py, unmodified, from its own tree) trains on our npz
# export a few steps, then rolls out the test split (scripts/gns_check.py). GNS is not on
# PyPI: GNS_DIR is a checkout of it (cloned at GNS_COMMIT when absent). Its venv, .venv-gns,
# borrows the project venv's torch and numpy through a .pth file like .venv-lb; torch-cluster
# (its radius graph) is source-only on PyPI, so it is built against that torch.
GNS_DIR ?= .gns
GNS_COMMIT := 3b8fb5cc143690f061a721b63bde3e49eb8f8520
GNS_VENV := .venv-gns
GNS_REQ := scripts/gns-requirements.txt
GNS_STAMP := $(GNS_VENV)/.installed-$(shell sha256sum $(GNS_REQ) | cut -c1-16)

$(GNS_STAMP): $(GNS_REQ) $(STAMP)
	@test -x $(GNS_VENV)/bin/python || python3 -m venv $(GNS_VENV)
	$(PY) -c '$(PURELIB)' > "$$($(GNS_VENV)/bin/python -c '$(PURELIB)')/hgbench-project-venv.pth"
	$(GNS_VENV)/bin/pip install --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
		-r $(GNS_REQ)
	MAX_JOBS=$(JOBS) $(GNS_VENV)/bin/pip install --quiet --disable-pip-version-check --no-deps \
		--no-build-isolation --no-binary=torch-cluster torch-cluster==1.6.3
	@rm -f $(GNS_VENV)/.installed-*
	@touch $@

$(GNS_DIR)/gns/train.py:
	git clone --quiet https://github.com/geoelements/gns $(GNS_DIR)
	git -C $(GNS_DIR) checkout --quiet $(GNS_COMMIT)

check-gns: build $(GNS_STAMP) $(GNS_DIR)/gns/train.py
	$(HARNESS) dataset --config configs/dataset/$(CONFIG).toml --jobs $(JOBS)
	$(HARNESS) export --format gns --dataset data/$(CONFIG) --out data/$(CONFIG)-gns
	$(GNS_VENV)/bin/python scripts/gns_check.py $(GNS_DIR) data/$(CONFIG)-gns --out results/gns-check

# Issue 41: Taichi Elements, the paper's data source, runs this solver's reference scenes (the
# dam break, a sand column, a snow drop) beside it: generator::taichi_elements. It is not on
# PyPI: TE_DIR is a checkout of it (cloned at TE_COMMIT when absent), run unmodified in the
# project venv, whose Taichi 1.7.4 it takes.
TE_DIR ?= .taichi-elements
TE_COMMIT := 2451c9843a7058a1edcd10e448460f4ba509ecc4

$(TE_DIR)/engine/mpm_solver.py:
	git clone --quiet https://github.com/taichi-dev/taichi_elements $(TE_DIR)
	git -C $(TE_DIR) checkout --quiet $(TE_COMMIT)

check-taichi-elements: build $(TE_DIR)/engine/mpm_solver.py
	$(HARNESS) bench taichi-elements --te-dir $(TE_DIR) --python $(PY) --out results/taichi-elements
