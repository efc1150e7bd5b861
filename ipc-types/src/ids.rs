//! Validated identifiers: the run id that isolates a fleet, a robot's id, a host's name.

use core::fmt;

use crate::MAX_ROBOTS;

/// Why an identifier was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IdParseError {
    /// The id is empty or longer than its limit.
    BadLength {
        /// The limit in characters.
        max: usize,
    },
    /// The id holds a character outside `[a-z0-9-]`.
    BadCharacter(char),
    /// A robot id at or beyond [`MAX_ROBOTS`], or not a number.
    BadRobot,
}

impl fmt::Display for IdParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IdParseError::BadLength { max } => write!(f, "must be 1 to {max} characters long"),
            IdParseError::BadCharacter(c) => {
                write!(f, "may hold only a-z, 0-9 and '-', not {c:?}")
            }
            IdParseError::BadRobot => {
                write!(f, "must be a number below {MAX_ROBOTS}")
            }
        }
    }
}

impl std::error::Error for IdParseError {}

fn check_token(s: &str, max: usize) -> Result<(), IdParseError> {
    if s.is_empty() || s.len() > max {
        return Err(IdParseError::BadLength { max });
    }
    if let Some(c) = s
        .chars()
        .find(|c| !(c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '-'))
    {
        return Err(IdParseError::BadCharacter(c));
    }
    Ok(())
}

/// The id of one run of a fleet: lowercase letters, digits and '-', at most 24 characters.
///
/// Every service name and the run's iceoryx2 prefix derive from it, so two runs with
/// different ids never see each other. It never holds '_', which separates it from the
/// host name in the prefix (see [`crate::services::prefix`]).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    /// Longest accepted run id.
    pub const MAX_LEN: usize = 24;

    /// Validates `s` as a run id.
    pub fn new(s: &str) -> Result<Self, IdParseError> {
        check_token(s, Self::MAX_LEN)?;
        Ok(Self(s.to_owned()))
    }

    /// A fresh id, unique on this host: time and process id, in base 36.
    pub fn generate() -> Self {
        let ns = crate::clock::monotonic_ns() ^ (std::process::id() as u64).rotate_left(40);
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let mixed = crate::rng::mix(ns ^ wall.rotate_left(17));
        Self(base36(mixed)[..10].to_owned())
    }

    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::with_capacity(13);
    for _ in 0..13 {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
    }
    String::from_utf8(out).expect("base-36 digits are ASCII")
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl core::str::FromStr for RunId {
    type Err = IdParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

/// A robot's index in its fleet, below [`MAX_ROBOTS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RobotId(u16);

impl RobotId {
    /// Validates `id`.
    pub fn new(id: usize) -> Result<Self, IdParseError> {
        if id < MAX_ROBOTS {
            Ok(Self(id as u16))
        } else {
            Err(IdParseError::BadRobot)
        }
    }

    /// The id as an index into per-robot arrays.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

impl fmt::Display for RobotId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl core::str::FromStr for RobotId {
    type Err = IdParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let n: usize = s.parse().map_err(|_| IdParseError::BadRobot)?;
        Self::new(n)
    }
}

/// The name of a host in a fleet that spans several: same alphabet as [`RunId`], at most 16
/// characters.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct HostName(String);

impl HostName {
    /// Longest accepted host name.
    pub const MAX_LEN: usize = 16;

    /// Validates `s` as a host name.
    pub fn new(s: &str) -> Result<Self, IdParseError> {
        check_token(s, Self::MAX_LEN)?;
        Ok(Self(s.to_owned()))
    }

    /// The name as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for HostName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl core::str::FromStr for HostName {
    type Err = IdParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_checked() {
        assert!(RunId::new("abc-12").is_ok());
        assert_eq!(RunId::new(""), Err(IdParseError::BadLength { max: 24 }));
        assert_eq!(RunId::new("a_b"), Err(IdParseError::BadCharacter('_')));
        assert_eq!(RunId::new("A"), Err(IdParseError::BadCharacter('A')));
        assert!(RunId::new(&"a".repeat(25)).is_err());
    }

    #[test]
    fn generated_run_ids_are_valid_and_differ() {
        let a = RunId::generate();
        let b = RunId::generate();
        assert!(RunId::new(a.as_str()).is_ok());
        assert_ne!(a, b);
    }

    #[test]
    fn robot_ids_stop_at_the_payload_limit() {
        assert!(RobotId::new(MAX_ROBOTS - 1).is_ok());
        assert_eq!(RobotId::new(MAX_ROBOTS), Err(IdParseError::BadRobot));
        assert_eq!("7".parse::<RobotId>().unwrap().index(), 7);
    }
}
