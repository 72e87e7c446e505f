# Protocol area: `make generate` regenerates the PDMS codecs, docs tables and vectors from protocol/pdms.toml.
# `make test` first checks that the checked-in generated files are fresh (under a second).

.PHONY: generate protocol-check

generate: $(VENV_STAMP)
	$(PY) protocol/generate.py

protocol-check: $(VENV_STAMP)
	$(PY) protocol/generate.py --check

test-prereqs: protocol-check
