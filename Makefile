# The two commands of the README, and the set-up both run first.
#   make run    the main job
#   make test   formatting, lints (each feature set), the whole test suite, each layer's unit
#               tests alone, the docs (scripts/docs-check.sh), the package
#               (scripts/package-check.sh), a crate that depends on this one
#               (scripts/dependent-check.sh), and the real-Slurm sweep test
#               (scripts/slurm-test.sh installs slurm-wlm and munge with apt where missing,
#               runs a one-node cluster on localhost, and prints SKIP where it cannot)
# `make setup` fetches MuJoCo 3.17.0 and the Gymnasium 1.4.0 task models into ./vendor
# (scripts/setup-vendor.sh) and installs Debian's Mesa EGL packages where missing, for
# headless rendering (scripts/setup-render.sh); both quick and silent once done.

CARGO ?= cargo

.PHONY: setup run test
setup:
	@scripts/setup-vendor.sh
	@scripts/setup-render.sh

# OPAC (Table 4) on InvertedPendulum-v5, with two changes for a ~15-minute budget on two
# vCPUs: 256-unit layers (a quarter of the 512-unit layers' cost) and 5,000 random steps.
# Leaves $(RUN)/{config.json,eval.csv,train.csv,curve.png,checkpoint/} and policy.gif, the
# trained policy's first evaluation episode (opac render). `opac status` says where an
# earlier run there stands: a finished one is left as it is (with a note on how to redo
# it), an interrupted one is resumed from its checkpoint, one stopped before its first
# checkpoint starts again. `make run RUN=runs/other` writes beside it.
RUN ?= runs/opac-invpend
TRAIN_FLAGS = --env InvertedPendulum-v5 --algo opac --steps 25000 --random-steps 5000 --hidden 256,256 --eval-every 2500 --eval-episodes 10 --seed 0

run: setup
	@status=$$($(CARGO) run --release --quiet -- status --run $(RUN)) || exit 2; \
	case "$$status" in \
	finished*) \
	  echo "make run: $(RUN) already holds a finished run (see $(RUN)/curve.png and eval.csv)."; \
	  echo "To redo it, remove it first (rm -r $(RUN)), or write beside it: make run RUN=runs/opac-invpend-2";; \
	resumable*) \
	  echo "make run: resuming the interrupted run in $(RUN)"; \
	  $(CARGO) run --release -- train --resume $(RUN);; \
	unstarted*) \
	  $(CARGO) run --release -- train $(TRAIN_FLAGS) --out $(RUN) --force;; \
	absent*) \
	  $(CARGO) run --release -- train $(TRAIN_FLAGS) --out $(RUN);; \
	*) \
	  echo "make run: $(RUN) is $$status; choose another folder: make run RUN=runs/other" >&2; exit 2;; \
	esac
	@if [ ! -f $(RUN)/policy.gif ] && $(CARGO) run --release --quiet -- status --run $(RUN) | grep -q '^finished'; then \
	  $(CARGO) run --release --quiet -- render --run $(RUN) || echo "make run: no policy.gif (the message above says why)"; \
	fi

# The sequence, and the lints, docs and dependent crate that build beside it in target
# folders of their own, are scripts/make-test.sh's.
test: setup
	@CARGO=$(CARGO) OPAC_SKIP_LOG=$(CURDIR)/target/make-test-skipped.txt \
	  OPAC_TEST_OUTPUT=$(CURDIR)/target/make-test-output.txt scripts/make-test.sh
