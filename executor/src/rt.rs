//! Real-time primitives: SCHED_FIFO, core pinning, memory locking, absolute-time sleep, thread CPU clock.
