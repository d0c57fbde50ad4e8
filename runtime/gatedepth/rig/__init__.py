"""The hardware-in-the-loop rig: gatedd in a QEMU VM on Debian's stock kernel (real SocketCAN over
SLCAN, real gpio-sim lines), a simulated gated camera and vehicle on the host, the frame ring over
ivshmem. Used by tests/hil, ``gatedepth demo``, ``gatedepth record`` and ``make bench-hil``.

Modules: kernel (Debian kernel + gpio-sim, cached), initramfs, vm (QEMU launcher), rig (the
assembled rig), camera_proto / camera_server (camera_sim_proto.h host side), vehicle (CanTSyn master
+ VehicleState), ringview (ring auditor/reader), depth_runtime (newest-first decoding process),
session (rig or host-only chain for the commands), recorder, rgb, bench.
"""
