//! fleet's integration tests: each drives the real `fleet` binary, which starts real world
//! and robot processes talking over real iceoryx2. Build the workspace first
//! (`cargo build --workspace`); every test uses its own run id, so they run in parallel.

// Helpers: binaries, run ids, process and shared-memory inspection.
mod support;

// The command line: scenarios, check, show, and refusing bad input with exit code 2.
mod cli;
// A whole run: outputs, determinism, processes during and after, two fleets at once.
mod run;
// Deaths: a robot SIGKILLed mid-run, the supervisor SIGKILLed mid-run.
mod deaths;
// Untrusted shared memory: garbage published into a robot's services.
mod garbage;
// Fault injection: kills, restarts, chaos, the world killed, pauses, partitions, lossy links.
mod faults;
// Fixture robots that misbehave on purpose: crash, hang, ignore SIGTERM.
mod fixtures;
// run.mcap: a scene per tick, the CSV row for row, the events, readable after a failed run.
mod mcap;
// fleet run --live: a Foxglove WebSocket client sees the channels and the robots moving.
mod live;
// Two hosts on one machine: two iceoryx2 prefixes joined by the run's Zenoh tunnel, an agent.
mod multihost;
// fleet bench: the keys of its numbers, no allocation per tick, realtime deadline accounting.
mod bench;
