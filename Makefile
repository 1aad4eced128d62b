# The two commands of the README.
#   make demo   install the package and run the main job (snmnn demo)
#   make test   install the package with its test extras and run every test
PYTHON ?= python3

.PHONY: demo test install install-test

install:
	$(PYTHON) -m pip install -q .

install-test:
	$(PYTHON) -m pip install -q ".[test]"

demo: install
	snmnn demo --out out/demo

test: install-test
	cargo test --release
	$(PYTHON) -m pytest -q
