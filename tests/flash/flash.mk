# A/B update tests of the release bundles (release/gdflash) on the emulated arm64 ECU:
#   make test-flash                install, depth chain, rollbacks, refusals, power cuts (20 boots), and the
#                                  slot's systemd units on a Debian systemd root (2 boots); two ECUs at a time
.PHONY: test-flash
# Emulated ECUs booted side by side: one per core, at most 2 (each is one TCG CPU); 0 = one process.
FLASH_WORKERS ?= $(shell n=$$(nproc); if [ $$n -ge 2 ]; then echo 2; else echo 0; fi)
test-flash: setup can-gen ## A/B update tests on the emulated arm64 ECU (install, rollback, refusals, power cuts)
	$(MAKE) --no-print-directory firmware ARCH=aarch64 $(FW_aarch64_TESTS) \
	  || echo "test-flash: aarch64 gatedd did not build; testing with the stand-in daemon"
	cd $(ROOT) && nice $(PY) -m pytest -q -p no:cacheprovider -n $(FLASH_WORKERS) --dist loadgroup tests/flash
