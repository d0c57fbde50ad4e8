# bundle / flash rules (owned by the flash work). Placeholder until it lands.
.PHONY: dist flash test-flash
dist: setup ## signed aarch64 bundle
flash: setup ## install a bundle on an ECU (ECU=user@host or ECU=emulated)
test-flash: setup
