//! Reading `run.mcap` back: the `trajectory.csv` of a record that has only its MCAP file (for
//! `fleet plot`), from the `/robot/<i>/state` channels.
//!
//! A file whose end is missing (a supervisor killed with SIGKILL cannot close it) is read up
//! to its last complete chunk.

use std::path::Path;

use super::StateMsg as State;
use crate::recorder::HEADER;
use anyhow::{Context, Result};

/// The rows `trajectory.csv` would hold, from the state channels of an MCAP file: the same
/// bytes, since the record keeps every float exactly.
pub fn trajectory_csv(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows: Vec<State> = Vec::new();
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .with_context(|| format!("{} is not an MCAP file", path.display()))?;
    for m in stream {
        // A file cut short ends in an error: keep what came before it.
        let Ok(m) = m else { break };
        if m.channel.topic.starts_with("/robot/") && m.channel.topic.ends_with("/state") {
            let s: State = serde_json::from_slice(&m.data).with_context(|| {
                format!("{}: a bad message on {}", path.display(), m.channel.topic)
            })?;
            rows.push(s);
        }
    }
    if rows.is_empty() {
        anyhow::bail!(
            "{} holds no /robot/<i>/state messages: it is not a fleet record",
            path.display()
        );
    }
    rows.sort_by_key(|r| (r.tick, r.robot));
    let mut out = String::with_capacity(rows.len() * 64);
    out.push_str(HEADER);
    out.push('\n');
    for r in rows {
        use std::fmt::Write;
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{}",
            r.t,
            r.robot,
            r.x,
            r.y,
            r.theta,
            r.v,
            r.omega,
            r.light,
            u8::from(r.alive)
        );
    }
    Ok(out)
}
