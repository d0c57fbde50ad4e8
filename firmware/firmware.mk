# firmware build rules (owned by the firmware work). Placeholder until it lands.
.PHONY: firmware test-firmware bench-firmware fuzz
firmware: setup ## build gatedd for the host (ARCH=aarch64 to cross-compile)
test-firmware: setup ## firmware unit tests: sanitizers, cppcheck, qemu-aarch64, bounded fuzz
bench-firmware: setup
fuzz: setup ## run the CAN receive-path fuzzer longer
