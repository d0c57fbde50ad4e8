# A/B update tests of the release bundles (release/gdflash) on the emulated arm64 ECU:
#   make test-flash                install, depth chain, rollbacks, refusals, power cuts (20 boots), and the
#                                  slot's systemd units on a Debian systemd root (2 boots); two ECUs at a time
#                                  from 6 cores up
.PHONY: test-flash
# Two emulated ECUs side by side from 6 cores up; 0 = one at a time. An ECU has two CPUs (release/gdflash/
# ecu.py), each a TCG thread on the host, and its I/O thread and the host side besides: one ECU keeps
# a 2-core host busy. With one CPU per ECU, two at once on 2 cores each ran at half speed (depth 0.012
# against 0.022-0.026 frames/s) and saved no time.
FLASH_WORKERS ?= $(shell n=$$(nproc); if [ $$n -ge 6 ]; then echo 2; else echo 0; fi)
test-flash: setup can-gen ## A/B update tests on the emulated arm64 ECU (install, rollback, refusals, power cuts)
	$(MAKE) --no-print-directory firmware ARCH=aarch64 $(FW_aarch64_TESTS) \
	  || echo "test-flash: aarch64 gatedd did not build; testing with the stand-in daemon"
	cd $(ROOT) && nice $(PY) -m pytest -q -p no:cacheprovider -n $(FLASH_WORKERS) --dist loadgroup tests/flash
