# HIL rig rules (owned by the HIL work). Placeholder until it lands.
.PHONY: hil test-hil bench-hil
hil: setup ## run the HIL scenarios in the QEMU rig
test-hil: setup
bench-hil: setup
