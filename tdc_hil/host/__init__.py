"""The machine both processes run on: realtime scheduling, CPU accounting, network namespaces.

Here because the controller and the simulated drive set themselves up the same way (SCHED_FIFO,
mlockall, the garbage collector held off) and neither may import the other's loop. Import rule:
``host`` imports nothing of tdc_hil but ``errors``.
"""
