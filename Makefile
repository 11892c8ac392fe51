# `make demo` runs the main job and `make test` the whole suite; both install what they need
# first (see .ci/deps.sh), so they work on a fresh Debian machine with only the Rust toolchain.

CARGO ?= cargo
# `cargo build` builds the vision worker `labflow-vision` beside it; `labflow` finds it there.
LABFLOW := target/release/labflow
EXAMPLES := protocols/cmc.lab protocols/qr_sort.lab protocols/scanner_pick.lab

.PHONY: all deps build demo test unit lint lean editor bench fuzz soundness soak-resume clean

all: build

deps:
	@bash .ci/deps.sh

build: deps
	$(CARGO) build --release --locked

# The main job: check the example protocols, compile the CMC protocol to its plan, dry-run it
# in virtual time, then run it 1,000 times over disturbances and noise; then QR sorting with
# every camera frame rendered and read by the OpenCV pipeline.
demo: build
	$(LABFLOW) check $(EXAMPLES)
	$(LABFLOW) plan protocols/cmc.lab
	$(LABFLOW) dry-run protocols/cmc.lab
	$(LABFLOW) dry-run protocols/cmc.lab --runs 1000
	$(LABFLOW) dry-run protocols/qr_sort.lab --vision rendered

# The whole suite: formatting, lints, unit and integration tests (the examples are checked clean
# by interpreter/check/tests/examples.rs), the example protocols' formatting, and the VS Code
# extension's tests when Node is present.
test: deps lint unit editor

editor:
	@if command -v npm >/dev/null 2>&1; then \
	  cd editors/vscode && npm ci --no-audit --no-fund && npm test; \
	else \
	  echo "npm not found: skipping the VS Code extension's tests"; \
	fi

unit:
	$(CARGO) test --workspace --locked

lint:
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

# `check`, `plan`, `fmt`, `explain` and `lsp` build without the runtime (no tokio or simulator;
# `labflow` never links OpenCV, only its vision worker does): the command without its default
# `runtime` feature. Not in `make test`: a second feature
# set rebuilds most dependencies (about 1.5 minutes); the checking crate's own purity is tested
# in the suite (interpreter/check/tests/purity.rs).
lean:
	$(CARGO) clippy -p labflow --no-default-features --bins --locked -- -D warnings

bench: deps
	$(CARGO) bench --workspace --locked

# Journals at length: dry-runs of the examples killed with SIGKILL at 1,000 seeded random moments
# each, resumed, and held to an uninterrupted run (`make test` kills at 8). About an hour.
soak-resume: deps
	LABFLOW_KILL_POINTS=1000 $(CARGO) test --release --locked --test resume -- --nocapture

# The differential soundness test at length: 100,000 generated programs (`make test` runs 3,000).
# SEED picks the first seed.
SEED ?= 0
soundness:
	LABFLOW_SOUNDNESS_CASES=100000 LABFLOW_SOUNDNESS_SEED=$(SEED) $(CARGO) test --locked -p labflow-runtime --test soundness -- --nocapture clean_programs

# Coverage-guided fuzzing of the parser and checker (needs a nightly toolchain and cargo-fuzz).
fuzz:
	cd fuzz && mkdir -p corpus/parse_check && cargo +nightly fuzz run parse_check corpus/parse_check seeds/parse_check -- -max_total_time=300

clean:
	$(CARGO) clean
