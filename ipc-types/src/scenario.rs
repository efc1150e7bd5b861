//! The scenario file model (SPEC §6): every key, its default, and the checks that make a
//! scenario possible.
//!
//! The supervisor parses and checks the user's file (with file and line in every error),
//! resolves it (every default filled in, per-controller tunables included) and writes the
//! result as `scenario.toml` into the output folder; the world and every robot read that
//! resolved file. It is therefore part of the contract between processes, and lives here.

use serde::{Deserialize, Serialize};

use crate::MAX_ROBOTS;

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Required: the scenario's name.
    pub name: String,
    /// Seed of every random draw of the run.
    pub seed: u64,
    /// Sim time to run, seconds.
    pub duration_s: f64,
    /// Tick length, seconds.
    pub dt_s: f64,
    /// Clock mode.
    pub mode: Mode,
    /// Ticks between trajectory rows.
    pub record_every: u32,
    /// The light field.
    pub field: Field,
    /// Sensor and ambient noise.
    pub noise: Noise,
    /// Communication model.
    pub comms: Comms,
    /// The robots.
    pub robots: Robots,
    /// The controller every robot runs.
    pub controller: ControllerCfg,
    /// When a robot counts as arrived, and the team as agreed.
    pub goal: Goal,
    /// Supervisor policy.
    pub supervisor: SupervisorCfg,
    /// Obstacles.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<Obstacle>,
    /// Scheduled faults.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<Fault>,
    /// Where the robots run when the fleet spans hosts (`[[hosts]]`); empty: all on one.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<Host>,
}

/// `[[hosts]]`: one host of a fleet that spans several, and the robots it runs.
///
/// The world and the supervisor run where `fleet run` starts, the *home* host: the entry with
/// `home = true`, if any, names it. Robots on no entry run at home too. Every other entry is a
/// host on which `fleet agent` runs the robots listed, in its own iceoryx2 prefix
/// (`services::prefix(run, Some(name))`), joined to home by the run's tunnel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Host {
    /// The host's name in the run: lowercase letters, digits and '-', at most 16 characters.
    pub name: String,
    /// Whether this is the home host (world and supervisor).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub home: bool,
    /// The robots it runs.
    #[serde(default)]
    pub robots: Vec<u32>,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            name: String::new(),
            seed: 1,
            duration_s: 20.0,
            dt_s: 0.01,
            mode: Mode::Lockstep,
            record_every: 1,
            field: Field::default(),
            noise: Noise::default(),
            comms: Comms::default(),
            robots: Robots::default(),
            controller: ControllerCfg::default(),
            goal: Goal::default(),
            supervisor: SupervisorCfg::default(),
            obstacles: Vec::new(),
            faults: Vec::new(),
            hosts: Vec::new(),
        }
    }
}

/// Clock mode (SPEC §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Deterministic: the world waits for every live robot each tick.
    Lockstep,
    /// The world integrates on the wall clock.
    Realtime,
}

impl Mode {
    /// The name used in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

/// Light field kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FieldKind {
    /// F* − q_x (x−x*)² − q_y (y−y*)².
    Quadratic,
    /// F* exp(−|p−p*|²/2σ²).
    Gaussian,
    /// I·h0/(|p−p*|² + h0²)^{3/2}.
    Lamp,
}

/// `[field]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Field {
    /// Field kind.
    pub kind: FieldKind,
    /// Source position p*.
    pub source: [f64; 2],
    /// F* (quadratic, gaussian) or lamp intensity I.
    pub peak: f64,
    /// Quadratic q_x, q_y.
    pub curvature: [f64; 2],
    /// Gaussian σ, metres.
    pub sigma_m: f64,
    /// Lamp height h0 over the floor, metres.
    pub height_m: f64,
}

impl Default for Field {
    fn default() -> Self {
        Self {
            kind: FieldKind::Quadratic,
            source: [0.0, 0.0],
            peak: 10.0,
            curvature: [1.0, 1.0],
            sigma_m: 1.0,
            height_m: 0.5,
        }
    }
}

impl Field {
    /// The source light S(p) at `p`, without ambient light or noise.
    pub fn value(&self, p: [f64; 2]) -> f64 {
        let dx = p[0] - self.source[0];
        let dy = p[1] - self.source[1];
        let r2 = dx * dx + dy * dy;
        match self.kind {
            FieldKind::Quadratic => {
                self.peak - self.curvature[0] * dx * dx - self.curvature[1] * dy * dy
            }
            FieldKind::Gaussian => self.peak * (-r2 / (2.0 * self.sigma_m * self.sigma_m)).exp(),
            FieldKind::Lamp => {
                let h = self.height_m;
                self.peak * h / (r2 + h * h).powf(1.5)
            }
        }
    }

    /// S(p*), the largest value of the field.
    pub fn peak_value(&self) -> f64 {
        self.value(self.source)
    }
}

/// `[noise]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Noise {
    /// Standard deviation of n and n'.
    pub sensor_std: f64,
    /// Standard deviation of the position measurement, metres.
    pub position_std_m: f64,
    /// Ambient level A0.
    pub ambient_level: f64,
    /// Ambient gradient g (per metre).
    pub ambient_gradient: [f64; 2],
    /// Flicker depth m.
    pub flicker_depth: f64,
    /// Flicker frequency, Hz.
    pub flicker_hz: f64,
    /// Stationary standard deviation of the Ornstein–Uhlenbeck drift b(t).
    pub drift_std: f64,
    /// Correlation time of the drift, seconds.
    pub drift_tau_s: f64,
    /// Standard deviation of the per-robot reference gain mismatch δ_i.
    pub gain_mismatch_std: f64,
    /// Distance of the reference sensor behind the main sensor, metres.
    pub ref_offset_m: f64,
    /// Integration window of both light sensors, seconds. Each reading averages the light
    /// over this window, which ends at a seeded instant inside the tick, so that a flicker at
    /// a multiple of the tick rate is not aliased into a constant.
    pub sensor_window_s: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Self {
            sensor_std: 0.01,
            position_std_m: 0.0,
            ambient_level: 0.0,
            ambient_gradient: [0.0, 0.0],
            flicker_depth: 0.0,
            flicker_hz: 100.0,
            drift_std: 0.0,
            drift_tau_s: 1.0,
            gain_mismatch_std: 0.0,
            ref_offset_m: 0.05,
            sensor_window_s: 0.001,
        }
    }
}

/// Communication topology.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Topology {
    /// Every robot hears every other.
    All,
    /// Robot i hears i−1 and i+1 (mod N).
    Ring,
    /// Robot i hears those within `range_m` in line of sight.
    Range,
}

impl Topology {
    /// The name used in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Topology::All => "all",
            Topology::Ring => "ring",
            Topology::Range => "range",
        }
    }

    /// How many teammates each robot of a team of `n` hears while every link is up, where the
    /// topology fixes it; `None` for `range`, where who hears whom changes as the robots move.
    pub fn hears(self, n: usize) -> Option<usize> {
        match self {
            Topology::All => Some(n.saturating_sub(1)),
            Topology::Ring => Some(n.saturating_sub(1).min(2)),
            Topology::Range => None,
        }
    }
}

/// `[comms]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Comms {
    /// Topology.
    pub topology: Topology,
    /// Range of `range`, metres.
    pub range_m: f64,
    /// Lockstep: a robot at tick k uses beacons of tick k−1−delay_ticks.
    pub delay_ticks: u32,
    /// Realtime: delay added at the receiver, milliseconds.
    pub delay_ms: f64,
    /// Realtime: jitter added at the receiver, milliseconds.
    pub jitter_ms: f64,
    /// Bernoulli loss probability per beacon and link.
    pub loss: f64,
    /// Duplication probability per beacon and link.
    pub duplicate: f64,
}

impl Default for Comms {
    fn default() -> Self {
        Self {
            topology: Topology::All,
            range_m: 10.0,
            delay_ticks: 0,
            delay_ms: 0.0,
            jitter_ms: 0.0,
            loss: 0.0,
            duplicate: 0.0,
        }
    }
}

/// How start poses are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    /// Seeded rejection sampling in `init_box`.
    Uniform,
    /// `poses`, one per robot.
    Explicit,
}

/// `[robots]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Robots {
    /// Number of robots.
    pub count: u32,
    /// Body radius r, metres.
    pub radius_m: f64,
    /// Speed limit, m/s.
    pub v_max: f64,
    /// Turn-rate limit, rad/s.
    pub omega_max: f64,
    /// Distance of the main light sensor ahead of the centre, metres.
    pub sensor_offset_m: f64,
    /// Start-pose mode.
    pub init: Init,
    /// [[x_min, x_max], [y_min, y_max]] for uniform starts.
    pub init_box: [[f64; 2]; 2],
    /// Range of the initial forward speed, m/s.
    pub init_speed: [f64; 2],
    /// Explicit start poses [x, y, θ].
    pub poses: Vec<[f64; 3]>,
    /// Smallest centre distance between two starts, metres.
    pub min_start_separation_m: f64,
}

impl Default for Robots {
    fn default() -> Self {
        Self {
            count: 3,
            radius_m: 0.05,
            v_max: 2.0,
            omega_max: 6.0,
            sensor_offset_m: 0.0,
            init: Init::Uniform,
            init_box: [[-1.5, 1.5], [-1.5, 1.5]],
            init_speed: [-1.0, 1.0],
            poses: Vec::new(),
            min_start_separation_m: 0.3,
        }
    }
}

/// Controller family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Classic extremum seeking (Zhang et al. 2007).
    Esc,
    /// The seed paper's algorithm.
    NmSsc,
    /// Cooperative least-squares gradient.
    Gradient,
}

impl ControllerKind {
    /// Every kind, in the order the tables list them.
    pub const ALL: [ControllerKind; 3] = [
        ControllerKind::Esc,
        ControllerKind::NmSsc,
        ControllerKind::Gradient,
    ];

    /// The kind named `s` ([`as_str`](Self::as_str)).
    pub fn from_name(s: &str) -> Option<ControllerKind> {
        Self::ALL.into_iter().find(|k| k.as_str() == s)
    }

    /// The name used in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            ControllerKind::Esc => "esc",
            ControllerKind::NmSsc => "nm-ssc",
            ControllerKind::Gradient => "gradient",
        }
    }
}

/// Where nm-ssc applies its modified dither.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DitherOn {
    /// Forward speed (the paper's Figure 3 text; SPEC's default).
    Speed,
    /// Heading rate (the paper's Eq. 8).
    Heading,
}

/// `[controller]`. Tunables left out take the defaults of the chosen controller
/// ([`ControllerCfg::resolved`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerCfg {
    /// Controller family.
    pub kind: ControllerKind,
    /// Constant turn rate ω0 of the ESC loop, rad/s.
    pub omega0: f64,
    /// Use main − reference instead of main (nm-ssc, gradient).
    pub noise_cancellation: bool,
    /// F of W-MSR and of the trimmed fit.
    pub resilience_f: u32,
    /// Safety distance D_s between robot bodies in the CBF filter, metres.
    pub safety_distance_m: f64,
    /// nm-ssc: where the modified dither acts.
    pub dither_on: DitherOn,
    /// Dither amplitude (esc: a in metres; nm-ssc: initial A).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dither_amplitude: Option<f64>,
    /// Dither frequency ω_d, rad/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dither_omega: Option<f64>,
    /// nm-ssc: initial dither offset D.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dither_offset: Option<f64>,
    /// Demodulation gain c.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// Washout high-pass corner h, rad/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub washout_h: Option<f64>,
    /// Look-ahead distance ℓ of the safety filter's control point, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lookahead_m: Option<f64>,
    /// Class-K gain γ of the CBF condition ḣ ≥ −γ h.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cbf_gamma: Option<f64>,
    /// Weight of the pull towards the shared source estimate (nm-ssc), or of the gradient
    /// step (gradient).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub consensus_gain: Option<f64>,
    /// nm-ssc, gradient: how far the robot travels, in metres, while an old reading's weight
    /// in its local quadratic fit of the field falls by a factor e.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fit_memory_m: Option<f64>,
    /// nm-ssc, gradient: time constant, in seconds, with which the robot's share of the
    /// shared source estimate follows its own estimate between W-MSR steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimate_tau_s: Option<f64>,
    /// nm-ssc, gradient: a robot without an own estimate and with fewer than 2F + 1
    /// neighbours reporting one (a ring hears two) takes the team's estimate once at least
    /// F + 1 of them report values that agree within this many metres in each coordinate.
    /// Off (`0`) unless set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub join_agreement_m: Option<f64>,
    /// nm-ssc: keep a second running fit of the own readings in the form a point lamp makes a
    /// paraboloid (J^(−2/3)), and use whichever of the two fits the readings better
    /// (docs/controllers.md §3 step 2). On unless set to false (stop 35; off before).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lamp_form: Option<bool>,
}

impl Default for ControllerCfg {
    fn default() -> Self {
        Self {
            kind: ControllerKind::NmSsc,
            omega0: 1.0,
            noise_cancellation: true,
            resilience_f: 1,
            safety_distance_m: 0.15,
            dither_on: DitherOn::Speed,
            dither_amplitude: None,
            dither_omega: None,
            dither_offset: None,
            gain: None,
            washout_h: None,
            lookahead_m: None,
            cbf_gamma: None,
            consensus_gain: None,
            fit_memory_m: None,
            estimate_tau_s: None,
            join_agreement_m: None,
            lamp_form: None,
        }
    }
}

/// A controller's default tunables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tunables {
    /// Dither amplitude.
    pub dither_amplitude: f64,
    /// Dither frequency, rad/s.
    pub dither_omega: f64,
    /// Dither offset.
    pub dither_offset: f64,
    /// Demodulation gain.
    pub gain: f64,
    /// Washout corner, rad/s.
    pub washout_h: f64,
    /// Look-ahead distance, metres.
    pub lookahead_m: f64,
    /// CBF class-K gain.
    pub cbf_gamma: f64,
    /// Consensus or gradient-step gain.
    pub consensus_gain: f64,
    /// Travel over which the local fit forgets, metres.
    pub fit_memory_m: f64,
    /// Time constant of the shared estimate's pull towards the own estimate, seconds.
    pub estimate_tau_s: f64,
}

impl ControllerKind {
    /// The defaults of this controller's tunables (documented in docs/controllers.md).
    pub fn default_tunables(self) -> Tunables {
        match self {
            // Zhang et al. 2007 tune the forward velocity with a dither far faster than the
            // turn rate ω0 = 1 rad/s: a = 5 cm at ω_d = 20 rad/s gives a dither speed of
            // 1 m/s, within v_max = 2 m/s.
            ControllerKind::Esc => Tunables {
                dither_amplitude: 0.05,
                dither_omega: 20.0,
                dither_offset: 0.0,
                gain: 6.0,
                washout_h: 2.0,
                lookahead_m: 0.05,
                cbf_gamma: 5.0,
                consensus_gain: 0.0,
                fit_memory_m: 1.0,
                estimate_tau_s: 0.5,
            },
            // The paper's reference signal 0.5 + 1.5 sin(πt) (SPEC §4).
            ControllerKind::NmSsc => Tunables {
                dither_amplitude: 1.5,
                dither_omega: core::f64::consts::PI,
                dither_offset: 0.5,
                gain: 6.0,
                washout_h: 2.0,
                lookahead_m: 0.005,
                cbf_gamma: 40.0,
                consensus_gain: 3.0,
                fit_memory_m: 1.0,
                estimate_tau_s: 0.5,
            },
            ControllerKind::Gradient => Tunables {
                dither_amplitude: 0.05,
                dither_omega: 20.0,
                dither_offset: 0.0,
                gain: 6.0,
                washout_h: 2.0,
                lookahead_m: 0.005,
                cbf_gamma: 40.0,
                consensus_gain: 5.0,
                fit_memory_m: 1.0,
                estimate_tau_s: 0.5,
            },
        }
    }
}

impl ControllerCfg {
    /// This configuration with every tunable filled in from the controller's defaults.
    pub fn resolved(&self) -> ControllerCfg {
        let d = self.kind.default_tunables();
        ControllerCfg {
            dither_amplitude: Some(self.dither_amplitude.unwrap_or(d.dither_amplitude)),
            dither_omega: Some(self.dither_omega.unwrap_or(d.dither_omega)),
            dither_offset: Some(self.dither_offset.unwrap_or(d.dither_offset)),
            gain: Some(self.gain.unwrap_or(d.gain)),
            washout_h: Some(self.washout_h.unwrap_or(d.washout_h)),
            lookahead_m: Some(self.lookahead_m.unwrap_or(d.lookahead_m)),
            cbf_gamma: Some(self.cbf_gamma.unwrap_or(d.cbf_gamma)),
            consensus_gain: Some(self.consensus_gain.unwrap_or(d.consensus_gain)),
            fit_memory_m: Some(self.fit_memory_m.unwrap_or(d.fit_memory_m)),
            estimate_tau_s: Some(self.estimate_tau_s.unwrap_or(d.estimate_tau_s)),
            lamp_form: match self.kind {
                ControllerKind::NmSsc => Some(self.lamp_form()),
                _ => self.lamp_form,
            },
            ..self.clone()
        }
    }

    /// nm-ssc's `lamp_form`, on unless set to false.
    pub fn lamp_form(&self) -> bool {
        self.lamp_form.unwrap_or(true)
    }

    /// The tunables, from the configuration where given, else the defaults.
    pub fn tunables(&self) -> Tunables {
        let r = self.resolved();
        Tunables {
            dither_amplitude: r.dither_amplitude.unwrap_or_default(),
            dither_omega: r.dither_omega.unwrap_or_default(),
            dither_offset: r.dither_offset.unwrap_or_default(),
            gain: r.gain.unwrap_or_default(),
            washout_h: r.washout_h.unwrap_or_default(),
            lookahead_m: r.lookahead_m.unwrap_or_default(),
            cbf_gamma: r.cbf_gamma.unwrap_or_default(),
            consensus_gain: r.consensus_gain.unwrap_or_default(),
            fit_memory_m: r.fit_memory_m.unwrap_or_default(),
            estimate_tau_s: r.estimate_tau_s.unwrap_or_default(),
        }
    }
}

/// `[goal]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Goal {
    /// A robot within this distance of the source has reached it, metres.
    pub radius_m: f64,
    /// The team agrees when all honest estimates lie within this of each other, metres.
    pub consensus_eps_m: f64,
}

impl Default for Goal {
    fn default() -> Self {
        Self {
            radius_m: 0.2,
            consensus_eps_m: 0.1,
        }
    }
}

/// Restart policy (systemd's names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// A dead robot stays dead.
    Never,
    /// Restart a robot that died by a signal or a non-zero exit (an injected kill included).
    OnFailure,
    /// Restart a robot whenever it exits before the end of the run.
    Always,
}

/// The most `supervisor.spin_us` may be: a tenth of a second of spinning per wait.
pub const MAX_SPIN_US: u32 = 100_000;

/// `[supervisor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorCfg {
    /// Restart policy.
    pub restart: Restart,
    /// Restarts allowed within `restart_window_s`.
    pub max_restarts: u32,
    /// Window of `max_restarts`, seconds (sim time in lockstep).
    pub restart_window_s: f64,
    /// Delay before a restart, seconds (sim time in lockstep).
    pub restart_delay_s: f64,
    /// Wall-clock seconds the world waits for a robot before declaring it dead.
    pub lockstep_timeout_s: f64,
    /// Robots whose death ends the run with exit 1.
    pub required: Vec<u32>,
    /// Microseconds the world and every robot poll for their next message before they block
    /// on its event: 0 (the default) blocks at once. Spin-then-block, for small fleets with a
    /// core to spare per process; on a machine with fewer cores than processes it slows the
    /// fleet (docs/benchmarks.md).
    pub spin_us: u32,
}

impl Default for SupervisorCfg {
    fn default() -> Self {
        Self {
            restart: Restart::Never,
            max_restarts: 3,
            restart_window_s: 10.0,
            restart_delay_s: 0.0,
            lockstep_timeout_s: 10.0,
            required: Vec::new(),
            spin_us: 0,
        }
    }
}

/// `[[obstacles]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Obstacle {
    /// A disc.
    Circle {
        /// Centre [x, y].
        center: [f64; 2],
        /// Radius, metres.
        radius_m: f64,
    },
    /// An axis-aligned rectangle.
    Rect {
        /// Lower-left corner [x, y].
        min: [f64; 2],
        /// Upper-right corner [x, y].
        max: [f64; 2],
    },
}

impl Obstacle {
    /// Distance from `p` to the obstacle's boundary; negative inside.
    pub fn signed_distance(&self, p: [f64; 2]) -> f64 {
        match self {
            Obstacle::Circle { center, radius_m } => {
                let dx = p[0] - center[0];
                let dy = p[1] - center[1];
                (dx * dx + dy * dy).sqrt() - radius_m
            }
            Obstacle::Rect { min, max } => {
                let dx = (min[0] - p[0]).max(p[0] - max[0]);
                let dy = (min[1] - p[1]).max(p[1] - max[1]);
                if dx <= 0.0 && dy <= 0.0 {
                    dx.max(dy)
                } else {
                    (dx.max(0.0).powi(2) + dy.max(0.0).powi(2)).sqrt()
                }
            }
        }
    }

    /// The point of the obstacle closest to `p` (p itself when inside).
    pub fn closest_point(&self, p: [f64; 2]) -> [f64; 2] {
        match self {
            Obstacle::Circle { center, radius_m } => {
                let dx = p[0] - center[0];
                let dy = p[1] - center[1];
                let d = (dx * dx + dy * dy).sqrt();
                if d <= *radius_m {
                    p
                } else {
                    [center[0] + dx / d * radius_m, center[1] + dy / d * radius_m]
                }
            }
            Obstacle::Rect { min, max } => [p[0].clamp(min[0], max[0]), p[1].clamp(min[1], max[1])],
        }
    }
}

/// Which process a kill fault acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Process {
    /// A robot process (`robot` names it).
    #[default]
    Robot,
    /// The world process.
    World,
}

/// How a byzantine robot lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Lie {
    /// A fixed source estimate and light value.
    #[default]
    Fixed,
    /// Seeded uniform draws each beacon.
    Random,
    /// Its true estimate reflected through its position, its reading about the mean.
    Mirror,
}

/// `[[faults]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Fault {
    /// SIGKILL of a robot process or of the world.
    Kill(KillFault),
    /// SIGSTOP, then SIGCONT.
    Pause(PauseFault),
    /// A robot whose beacons lie.
    Byzantine(ByzantineFault),
    /// A partition of the team into groups.
    Partition(PartitionFault),
    /// Impairments on directed links.
    Link(LinkFault),
}

impl Fault {
    /// The fault's kind as written in the file.
    pub fn kind_str(&self) -> &'static str {
        match self {
            Fault::Kill(_) => "kill",
            Fault::Pause(_) => "pause",
            Fault::Byzantine(_) => "byzantine",
            Fault::Partition(_) => "partition",
            Fault::Link(_) => "link",
        }
    }
}

/// A kill fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KillFault {
    /// The robot to kill (required unless `process = "world"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<u32>,
    /// When, seconds of sim time.
    pub at_s: f64,
    /// Which process.
    #[serde(default)]
    pub process: Process,
    /// Restart the robot this long after the kill, whatever the policy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart_after_s: Option<f64>,
    /// Kill a random live robot (seeded) instead of a named one; `fleet run --chaos` writes
    /// these.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub chaos: bool,
}

/// A pause fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PauseFault {
    /// The robot to pause.
    pub robot: u32,
    /// When, seconds of sim time.
    pub at_s: f64,
    /// How long, seconds of sim time.
    pub for_s: f64,
}

/// A byzantine fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ByzantineFault {
    /// The lying robot.
    pub robot: u32,
    /// Start of the window, seconds.
    pub from_s: f64,
    /// End of the window, seconds (the end of the run when left out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_s: Option<f64>,
    /// How it lies.
    #[serde(default)]
    pub lie: Lie,
    /// `fixed`: the source estimate it reports.
    #[serde(default)]
    pub value: [f64; 2],
    /// `fixed`: the light value it reports (the field's peak when left out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub light_value: Option<f64>,
}

/// A partition fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartitionFault {
    /// The groups; links between different groups are down.
    pub groups: Vec<Vec<u32>>,
    /// Start, seconds.
    pub from_s: f64,
    /// End, seconds (the end of the run when left out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_s: Option<f64>,
}

/// A link fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkFault {
    /// Directed [from, to] links; every link when left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub links: Option<Vec<[u32; 2]>>,
    /// Start, seconds.
    pub from_s: f64,
    /// End, seconds (the end of the run when left out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_s: Option<f64>,
    /// Realtime delay, ms.
    #[serde(default)]
    pub delay_ms: f64,
    /// Realtime jitter, ms.
    #[serde(default)]
    pub jitter_ms: f64,
    /// Lockstep delay, ticks.
    #[serde(default)]
    pub delay_ticks: u32,
    /// Lockstep jitter, ticks.
    #[serde(default)]
    pub jitter_ticks: u32,
    /// Bernoulli loss.
    #[serde(default)]
    pub loss: f64,
    /// Gilbert–Elliott P(good→bad).
    #[serde(default)]
    pub ge_p_good_bad: f64,
    /// Gilbert–Elliott P(bad→good).
    #[serde(default)]
    pub ge_p_bad_good: f64,
    /// Gilbert–Elliott loss in the bad state.
    #[serde(default)]
    pub ge_loss_bad: f64,
    /// Duplication probability.
    #[serde(default)]
    pub duplicate: f64,
}

/// One thing wrong with a scenario: where (a dotted key path such as `robots.count` or
/// `faults[1].robot`) and what to do about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Dotted path of the offending key.
    pub path: String,
    /// What is wrong and how to fix it.
    pub message: String,
}

fn problem(path: impl Into<String>, message: impl Into<String>) -> Problem {
    Problem {
        path: path.into(),
        message: message.into(),
    }
}

/// A robot's start state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartState {
    /// Pose [x, y, θ].
    pub pose: [f64; 3],
    /// Initial forward speed, m/s.
    pub speed: f64,
}

/// Draws allowed before uniform start sampling gives up (SPEC §6).
pub const MAX_START_DRAWS: usize = 10_000;

impl Scenario {
    /// What the scenario asks of its controller that the controller cannot give, though it
    /// runs: one sentence each, for the user to read before the results (`fleet run`, `sweep`
    /// and `check` print them as notes). Today one: nm-ssc and gradient share their source
    /// estimate by W-MSR, which with `resilience_f` = F lets a robot without an own estimate
    /// take the team's only from 2F + 1 neighbours, and guarantees agreement only where the
    /// graph is robust enough for F (a complete graph needs 3F + 1 robots or more; a ring of
    /// four or more is not, for any F ≥ 1). A robot that hears fewer than 2F + 1 has neither:
    /// every robot of a ring (two neighbours) or of an `all` team of 2F + 1 or fewer. `range` is
    /// not judged: who hears whom changes as the robots move.
    pub fn advisories(&self) -> Vec<String> {
        let mut notes = Vec::new();
        let c = &self.controller;
        let f = c.resilience_f as usize;
        let shares = matches!(c.kind, ControllerKind::NmSsc | ControllerKind::Gradient);
        let n = self.robots.count as usize;
        let how = self.comms.topology.as_str();
        let hears = self.comms.topology.hears(n);
        if let Some(h) = hears.filter(|&h| shares && f > 0 && h < 2 * f + 1) {
            let joins = if c.join_agreement_m.is_some_and(|m| m > 0.0) && h > f {
                "takes the team's only where its neighbours agree (controller.join_agreement_m)"
            } else {
                "never takes the team's"
            };
            notes.push(format!(
                "controller.resilience_f = {f} asks for 2F + 1 = {} neighbours, and each robot \
                 hears {h} (comms.topology = \"{how}\", {n} robots): a robot without an own \
                 source estimate {joins}, and W-MSR does not guarantee that the robots' \
                 estimates agree (docs/controllers.md §3)",
                2 * f + 1
            ));
        }
        notes
    }

    /// The host robot `robot` runs on, `None` for the home host (world and supervisor).
    pub fn host_of(&self, robot: u32) -> Option<crate::ids::HostName> {
        self.hosts
            .iter()
            .filter(|h| !h.home)
            .find(|h| h.robots.contains(&robot))
            .and_then(|h| crate::ids::HostName::new(&h.name).ok())
    }

    /// The hosts other than home that run at least one robot, with their robots, in file order.
    pub fn remote_hosts(&self) -> Vec<(crate::ids::HostName, Vec<u32>)> {
        self.hosts
            .iter()
            .filter(|h| !h.home && !h.robots.is_empty())
            .filter_map(|h| {
                let name = crate::ids::HostName::new(&h.name).ok()?;
                let mut r: Vec<u32> = h
                    .robots
                    .iter()
                    .copied()
                    .filter(|&i| i < self.robots.count)
                    .collect();
                r.sort_unstable();
                r.dedup();
                Some((name, r))
            })
            .collect()
    }

    /// Moves `robots` to host `name` (the `--host NAME=IDS` flag): off every other host, onto
    /// that one (created if new, as a remote host unless it is the home entry).
    pub fn place(&mut self, name: &str, robots: &[u32]) {
        for h in &mut self.hosts {
            h.robots.retain(|r| !robots.contains(r));
        }
        match self.hosts.iter_mut().find(|h| h.name == name) {
            Some(h) => h.robots.extend_from_slice(robots),
            None => self.hosts.push(Host {
                name: name.to_owned(),
                home: false,
                robots: robots.to_vec(),
            }),
        }
    }

    fn host_problems(&self, p: &mut Vec<Problem>) {
        let mut seen_robot: Vec<Option<usize>> = Vec::new();
        let mut homes = 0;
        for (k, h) in self.hosts.iter().enumerate() {
            if let Err(e) = crate::ids::HostName::new(&h.name) {
                p.push(problem(
                    format!("hosts[{k}].name"),
                    format!(
                        "host name {:?} is not valid ({e}): use lowercase letters, digits and '-', at most {} characters",
                        h.name,
                        crate::ids::HostName::MAX_LEN
                    ),
                ));
            }
            if self.hosts[..k].iter().any(|o| o.name == h.name) {
                p.push(problem(
                    format!("hosts[{k}].name"),
                    format!(
                        "host {:?} is listed twice: give each host one [[hosts]] entry",
                        h.name
                    ),
                ));
            }
            if h.home {
                homes += 1;
                if homes > 1 {
                    p.push(problem(
                        format!("hosts[{k}].home"),
                        "only one host can be home (where the world and the supervisor run)",
                    ));
                }
            }
            for &r in &h.robots {
                if r >= self.robots.count {
                    p.push(problem(
                        format!("hosts[{k}].robots"),
                        format!(
                            "host {:?} lists robot {r}, but the fleet has robots 0 to {}",
                            h.name,
                            self.robots.count.saturating_sub(1)
                        ),
                    ));
                    continue;
                }
                let r = r as usize;
                if seen_robot.len() <= r {
                    seen_robot.resize(r + 1, None);
                }
                match seen_robot[r] {
                    Some(other) if other != k => p.push(problem(
                        format!("hosts[{k}].robots"),
                        format!(
                            "robot {r} is placed on host {:?} and on host {:?}: place each robot on one host",
                            self.hosts[other].name, h.name
                        ),
                    )),
                    _ => seen_robot[r] = Some(k),
                }
            }
        }
    }

    /// Number of steps of the run.
    pub fn ticks(&self) -> u64 {
        (self.duration_s / self.dt_s).round().max(0.0) as u64
    }

    /// The scenario with every default filled in, as `fleet scenario show` prints it and as
    /// the processes read it.
    pub fn resolved(&self) -> Scenario {
        let mut s = self.clone();
        s.controller = s.controller.resolved();
        for f in &mut s.faults {
            match f {
                Fault::Byzantine(b) => {
                    b.to_s.get_or_insert(self.duration_s);
                    b.light_value.get_or_insert(self.field.peak_value());
                }
                Fault::Partition(p) => {
                    p.to_s.get_or_insert(self.duration_s);
                }
                Fault::Link(l) => {
                    l.to_s.get_or_insert(self.duration_s);
                }
                Fault::Kill(_) | Fault::Pause(_) => {}
            }
        }
        s
    }

    /// Every reason the scenario cannot run, in file order; empty when it can.
    pub fn problems(&self) -> Vec<Problem> {
        let mut p = Vec::new();
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        self.host_problems(&mut p);
        if self.name.trim().is_empty() {
            p.push(problem(
                "name",
                "every scenario needs a name: add `name = \"...\"`",
            ));
        }
        if !finite_pos(self.duration_s) {
            p.push(problem(
                "duration_s",
                "duration_s must be a positive number of seconds",
            ));
        }
        if !finite_pos(self.dt_s) {
            p.push(problem(
                "dt_s",
                "dt_s must be a positive number of seconds, e.g. 0.01",
            ));
        } else if finite_pos(self.duration_s) && self.dt_s > self.duration_s {
            p.push(problem(
                "dt_s",
                "dt_s is longer than duration_s: the run would have no step",
            ));
        }
        if self.record_every == 0 {
            p.push(problem(
                "record_every",
                "record_every must be 1 or more ticks",
            ));
        }
        // Field.
        let f = &self.field;
        if !(f.peak.is_finite() && f.peak > 0.0) {
            p.push(problem("field.peak", "field.peak must be positive"));
        }
        if f.source.iter().any(|v| !v.is_finite()) {
            p.push(problem(
                "field.source",
                "field.source must be two finite numbers [x, y]",
            ));
        }
        match f.kind {
            FieldKind::Quadratic if f.curvature.iter().any(|&c| !(c.is_finite() && c > 0.0)) => p
                .push(problem(
                    "field.curvature",
                    "quadratic curvature [q_x, q_y] must be positive",
                )),
            FieldKind::Gaussian if !finite_pos(f.sigma_m) => p.push(problem(
                "field.sigma_m",
                "gaussian sigma_m must be positive",
            )),
            FieldKind::Lamp if !finite_pos(f.height_m) => {
                p.push(problem("field.height_m", "lamp height_m must be positive"))
            }
            _ => {}
        }
        // Noise.
        let n = &self.noise;
        for (k, v) in [
            ("sensor_std", n.sensor_std),
            ("position_std_m", n.position_std_m),
            ("ambient_level", n.ambient_level),
            ("flicker_depth", n.flicker_depth),
            ("flicker_hz", n.flicker_hz),
            ("drift_std", n.drift_std),
            ("gain_mismatch_std", n.gain_mismatch_std),
            ("ref_offset_m", n.ref_offset_m),
            ("sensor_window_s", n.sensor_window_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                p.push(problem(
                    format!("noise.{k}"),
                    format!("noise.{k} must be zero or positive"),
                ));
            }
        }
        if !finite_pos(n.drift_tau_s) {
            p.push(problem(
                "noise.drift_tau_s",
                "noise.drift_tau_s must be positive",
            ));
        }
        if n.ambient_gradient.iter().any(|v| !v.is_finite()) {
            p.push(problem(
                "noise.ambient_gradient",
                "noise.ambient_gradient must be finite",
            ));
        }
        // Comms.
        let c = &self.comms;
        if !finite_pos(c.range_m) {
            p.push(problem("comms.range_m", "comms.range_m must be positive"));
        }
        for (k, v) in [("loss", c.loss), ("duplicate", c.duplicate)] {
            if !(0.0..=1.0).contains(&v) {
                p.push(problem(
                    format!("comms.{k}"),
                    format!("comms.{k} is a probability: 0 to 1"),
                ));
            }
        }
        for (k, v) in [("delay_ms", c.delay_ms), ("jitter_ms", c.jitter_ms)] {
            if !(v.is_finite() && v >= 0.0) {
                p.push(problem(
                    format!("comms.{k}"),
                    format!("comms.{k} must be zero or positive"),
                ));
            }
        }
        if c.delay_ticks > 1000 {
            p.push(problem(
                "comms.delay_ticks",
                "comms.delay_ticks above 1000 is not supported",
            ));
        }
        // Robots.
        let r = &self.robots;
        let count = r.count as usize;
        if count == 0 {
            p.push(problem(
                "robots.count",
                "a fleet needs at least one robot: set robots.count to 1 or more",
            ));
        } else if count > MAX_ROBOTS {
            p.push(problem(
                "robots.count",
                format!("robots.count is at most {MAX_ROBOTS}"),
            ));
        }
        for (k, v) in [
            ("radius_m", r.radius_m),
            ("v_max", r.v_max),
            ("omega_max", r.omega_max),
        ] {
            if !finite_pos(v) {
                p.push(problem(
                    format!("robots.{k}"),
                    format!("robots.{k} must be positive"),
                ));
            }
        }
        if !(r.sensor_offset_m.is_finite() && r.sensor_offset_m >= 0.0) {
            p.push(problem(
                "robots.sensor_offset_m",
                "robots.sensor_offset_m must be zero or positive",
            ));
        }
        if !(r.min_start_separation_m.is_finite() && r.min_start_separation_m >= 0.0) {
            p.push(problem(
                "robots.min_start_separation_m",
                "must be zero or positive",
            ));
        }
        let b = r.init_box;
        if b.iter().flatten().any(|v| !v.is_finite()) || b[0][0] > b[0][1] || b[1][0] > b[1][1] {
            p.push(problem(
                "robots.init_box",
                "robots.init_box is [[x_min, x_max], [y_min, y_max]] with min <= max",
            ));
        }
        if r.init_speed.iter().any(|v| !v.is_finite()) || r.init_speed[0] > r.init_speed[1] {
            p.push(problem(
                "robots.init_speed",
                "robots.init_speed is [min, max] with min <= max",
            ));
        }
        if r.init == Init::Explicit && r.poses.len() != count {
            p.push(problem(
                "robots.poses",
                format!(
                    "init = \"explicit\" needs one pose per robot: {} given for {} robots",
                    r.poses.len(),
                    count
                ),
            ));
        }
        // Controller.
        let cc = &self.controller;
        if !(cc.omega0.is_finite()) {
            p.push(problem(
                "controller.omega0",
                "controller.omega0 must be finite",
            ));
        }
        if !(cc.safety_distance_m.is_finite() && cc.safety_distance_m >= 0.0) {
            p.push(problem(
                "controller.safety_distance_m",
                "must be zero or positive",
            ));
        }
        if !cc
            .join_agreement_m
            .is_none_or(|m| m.is_finite() && m >= 0.0)
        {
            p.push(problem(
                "controller.join_agreement_m",
                "controller.join_agreement_m must be zero or positive (0 turns it off)",
            ));
        }
        let t = cc.resolved();
        for (k, v) in [
            ("dither_amplitude", t.dither_amplitude),
            ("dither_omega", t.dither_omega),
            ("dither_offset", t.dither_offset),
            ("gain", t.gain),
            ("washout_h", t.washout_h),
            ("lookahead_m", t.lookahead_m),
            ("cbf_gamma", t.cbf_gamma),
            ("consensus_gain", t.consensus_gain),
            ("fit_memory_m", t.fit_memory_m),
            ("estimate_tau_s", t.estimate_tau_s),
        ] {
            let v = v.unwrap_or(0.0);
            if !(v.is_finite() && v >= 0.0) {
                p.push(problem(
                    format!("controller.{k}"),
                    format!("controller.{k} must be zero or positive"),
                ));
            }
        }
        // Goal.
        if !finite_pos(self.goal.radius_m) {
            p.push(problem("goal.radius_m", "goal.radius_m must be positive"));
        }
        if !finite_pos(self.goal.consensus_eps_m) {
            p.push(problem(
                "goal.consensus_eps_m",
                "goal.consensus_eps_m must be positive",
            ));
        }
        // Supervisor.
        let s = &self.supervisor;
        for (k, v) in [
            ("restart_window_s", s.restart_window_s),
            ("restart_delay_s", s.restart_delay_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                p.push(problem(
                    format!("supervisor.{k}"),
                    format!("supervisor.{k} must be zero or positive"),
                ));
            }
        }
        if !finite_pos(s.lockstep_timeout_s) {
            p.push(problem(
                "supervisor.lockstep_timeout_s",
                "must be a positive number of seconds",
            ));
        }
        if s.spin_us > MAX_SPIN_US {
            p.push(problem(
                "supervisor.spin_us",
                format!("must be at most {MAX_SPIN_US} microseconds (0: block at once)"),
            ));
        }
        for (i, &id) in s.required.iter().enumerate() {
            if id as usize >= count {
                p.push(problem(
                    format!("supervisor.required[{i}]"),
                    format!(
                        "robot {id} does not exist: ids run from 0 to {}",
                        count.saturating_sub(1)
                    ),
                ));
            }
        }
        // Obstacles.
        for (i, o) in self.obstacles.iter().enumerate() {
            match o {
                Obstacle::Circle { center, radius_m } => {
                    if center.iter().any(|v| !v.is_finite()) || !finite_pos(*radius_m) {
                        p.push(problem(
                            format!("obstacles[{i}]"),
                            "a circle needs a finite center and a positive radius_m",
                        ));
                    }
                }
                Obstacle::Rect { min, max } => {
                    if min.iter().chain(max).any(|v| !v.is_finite())
                        || min[0] >= max[0]
                        || min[1] >= max[1]
                    {
                        p.push(problem(
                            format!("obstacles[{i}]"),
                            "a rect needs min < max in both x and y",
                        ));
                    }
                }
            }
        }
        // Faults.
        let robot_ok = |id: u32| (id as usize) < count;
        let missing = |id: u32| {
            format!(
                "robot {id} does not exist: ids run from 0 to {}",
                count.saturating_sub(1)
            )
        };
        for (i, f) in self.faults.iter().enumerate() {
            let at = |k: &str| format!("faults[{i}].{k}");
            let time_ok = |v: f64| v.is_finite() && v >= 0.0;
            match f {
                Fault::Kill(k) => {
                    match (k.process, k.robot) {
                        (Process::Robot, None) if k.chaos => {}
                        (Process::Robot, Some(_)) if k.chaos => p.push(problem(
                            at("robot"),
                            "a chaos kill picks its robot at random: leave `robot` out",
                        )),
                        (Process::Robot, None) => p.push(problem(
                            at("robot"),
                            "a robot kill names its `robot` (or set process = \"world\")",
                        )),
                        (Process::Robot, Some(id)) if !robot_ok(id) => {
                            p.push(problem(at("robot"), missing(id)))
                        }
                        (Process::World, Some(_)) => {
                            p.push(problem(at("robot"), "a world kill names no robot"))
                        }
                        _ => {}
                    }
                    if !time_ok(k.at_s) {
                        p.push(problem(at("at_s"), "at_s must be zero or positive seconds"));
                    }
                    if let Some(r) = k.restart_after_s {
                        if !time_ok(r) {
                            p.push(problem(
                                at("restart_after_s"),
                                "restart_after_s must be zero or positive",
                            ));
                        }
                        if k.process == Process::World {
                            p.push(problem(
                                at("restart_after_s"),
                                "the world is never restarted: its death ends the run",
                            ));
                        }
                    }
                }
                Fault::Pause(k) => {
                    if !robot_ok(k.robot) {
                        p.push(problem(at("robot"), missing(k.robot)));
                    }
                    if !time_ok(k.at_s) {
                        p.push(problem(at("at_s"), "at_s must be zero or positive seconds"));
                    }
                    if !finite_pos(k.for_s) {
                        p.push(problem(at("for_s"), "for_s must be positive seconds"));
                    }
                }
                Fault::Byzantine(k) => {
                    if !robot_ok(k.robot) {
                        p.push(problem(at("robot"), missing(k.robot)));
                    }
                    window(&mut p, &at, k.from_s, k.to_s);
                    if k.value.iter().any(|v| !v.is_finite()) {
                        p.push(problem(
                            at("value"),
                            "value must be two finite numbers [x, y]",
                        ));
                    }
                }
                Fault::Partition(k) => {
                    window(&mut p, &at, k.from_s, k.to_s);
                    let mut seen = vec![false; count];
                    for g in &k.groups {
                        for &id in g {
                            if !robot_ok(id) {
                                p.push(problem(at("groups"), missing(id)));
                            } else if std::mem::replace(&mut seen[id as usize], true) {
                                p.push(problem(
                                    at("groups"),
                                    format!("robot {id} is in two groups"),
                                ));
                            }
                        }
                    }
                    if k.groups.len() < 2 {
                        p.push(problem(
                            at("groups"),
                            "a partition needs at least two groups",
                        ));
                    }
                }
                Fault::Link(k) => {
                    window(&mut p, &at, k.from_s, k.to_s);
                    for l in k.links.iter().flatten() {
                        for &id in l {
                            if !robot_ok(id) {
                                p.push(problem(at("links"), missing(id)));
                            }
                        }
                    }
                    for (name, v) in [
                        ("loss", k.loss),
                        ("ge_p_good_bad", k.ge_p_good_bad),
                        ("ge_p_bad_good", k.ge_p_bad_good),
                        ("ge_loss_bad", k.ge_loss_bad),
                        ("duplicate", k.duplicate),
                    ] {
                        if !(0.0..=1.0).contains(&v) {
                            p.push(problem(
                                at(name),
                                format!("{name} is a probability: 0 to 1"),
                            ));
                        }
                    }
                    for (name, v) in [("delay_ms", k.delay_ms), ("jitter_ms", k.jitter_ms)] {
                        if !(v.is_finite() && v >= 0.0) {
                            p.push(problem(
                                at(name),
                                format!("{name} must be zero or positive"),
                            ));
                        }
                    }
                }
            }
        }
        // Starts: only once the pieces they depend on are sound.
        if p.is_empty() {
            if let Err(e) = self.start_states() {
                p.push(e);
            }
        }
        p
    }

    /// The start state of every robot: the explicit poses, or seeded rejection sampling in
    /// the init box until each start clears the obstacles by its radius and the other starts
    /// by `min_start_separation_m` (SPEC §6). Start speeds are drawn in `init_speed`.
    pub fn start_states(&self) -> Result<Vec<StartState>, Problem> {
        let r = &self.robots;
        let count = r.count as usize;
        let mut seq = crate::rng::Sequence::new(self.seed, crate::rng::stream::INIT, 0, 0);
        let mut speeds = crate::rng::Sequence::new(self.seed, crate::rng::stream::INIT, 1, 0);
        let mut out: Vec<StartState> = Vec::with_capacity(count);
        let clear = |p: [f64; 2], placed: &[StartState]| -> Option<String> {
            for (k, o) in self.obstacles.iter().enumerate() {
                if o.signed_distance(p) < r.radius_m {
                    return Some(format!("inside or touching obstacles[{k}]"));
                }
            }
            for (j, s) in placed.iter().enumerate() {
                let d = ((p[0] - s.pose[0]).powi(2) + (p[1] - s.pose[1]).powi(2)).sqrt();
                if d < r.min_start_separation_m {
                    return Some(format!(
                        "{d:.3} m from robot {j}, closer than min_start_separation_m = {}",
                        r.min_start_separation_m
                    ));
                }
            }
            None
        };
        match r.init {
            Init::Explicit => {
                for (i, pose) in r.poses.iter().enumerate() {
                    if pose.iter().any(|v| !v.is_finite()) {
                        return Err(problem(
                            format!("robots.poses[{i}]"),
                            "poses must be finite [x, y, theta]",
                        ));
                    }
                    if let Some(why) = clear([pose[0], pose[1]], &out) {
                        return Err(problem(
                            format!("robots.poses[{i}]"),
                            format!("the start of robot {i} is {why}"),
                        ));
                    }
                    out.push(StartState {
                        pose: *pose,
                        speed: speeds.range(r.init_speed[0], r.init_speed[1]),
                    });
                }
            }
            Init::Uniform => {
                let [[x0, x1], [y0, y1]] = r.init_box;
                let mut draws = 0;
                while out.len() < count {
                    if draws == MAX_START_DRAWS {
                        return Err(problem(
                            "robots.init_box",
                            format!(
                                "{MAX_START_DRAWS} draws placed only {} of {count} robots: enlarge \
                                 init_box, lower min_start_separation_m or move obstacles",
                                out.len()
                            ),
                        ));
                    }
                    draws += 1;
                    let p = [seq.range(x0, x1), seq.range(y0, y1)];
                    let theta = seq.range(-core::f64::consts::PI, core::f64::consts::PI);
                    if clear(p, &out).is_none() {
                        out.push(StartState {
                            pose: [p[0], p[1], theta],
                            speed: speeds.range(r.init_speed[0], r.init_speed[1]),
                        });
                    }
                }
            }
        }
        Ok(out)
    }

    /// Whether robot `id` lies (is byzantine) at any time in the run.
    pub fn is_byzantine(&self, id: u32) -> bool {
        self.faults
            .iter()
            .any(|f| matches!(f, Fault::Byzantine(b) if b.robot == id))
    }
}

fn window(p: &mut Vec<Problem>, at: &dyn Fn(&str) -> String, from: f64, to: Option<f64>) {
    if !(from.is_finite() && from >= 0.0) {
        p.push(problem(
            at("from_s"),
            "from_s must be zero or positive seconds",
        ));
    }
    if let Some(t) = to {
        if !(t.is_finite() && t >= from) {
            p.push(problem(at("to_s"), "to_s must be a time after from_s"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Scenario {
        toml::from_str(s).unwrap()
    }

    #[test]
    fn an_empty_scenario_but_for_its_name_takes_the_documented_defaults() {
        let s = parse("name = \"x\"");
        assert_eq!(s.seed, 1);
        assert_eq!(s.duration_s, 20.0);
        assert_eq!(s.robots.count, 3);
        assert_eq!(s.controller.kind, ControllerKind::NmSsc);
        assert_eq!(s.ticks(), 2000);
        assert!(s.problems().is_empty());
    }

    /// A team where each robot hears fewer than 2F + 1 gets a note (a ring, an `all` team of
    /// three with F = 1); seven in `all`, F = 0, esc, and `range` get none.
    #[test]
    fn a_team_that_hears_fewer_than_two_f_plus_one_gets_a_note() {
        let notes = |toml: &str| parse(toml).advisories();
        let ring = notes("name = \"x\"\n[robots]\ncount = 6\n[comms]\ntopology = \"ring\"");
        assert_eq!(ring.len(), 1, "{ring:?}");
        assert!(
            ring[0].contains("hears 2") && ring[0].contains("never takes"),
            "{ring:?}"
        );
        let three = notes("name = \"x\"\n[robots]\ncount = 3");
        assert_eq!(three.len(), 1, "{three:?}");
        assert!(three[0].contains("\"all\", 3 robots"), "{three:?}");
        let agreeing = notes(
            "name = \"x\"\n[robots]\ncount = 6\n[comms]\ntopology = \"ring\"\n[controller]\njoin_agreement_m = 0.1",
        );
        assert!(
            agreeing[0].contains("only where its neighbours agree"),
            "{agreeing:?}"
        );
        for quiet in [
            "name = \"x\"\n[robots]\ncount = 7",
            "name = \"x\"\n[robots]\ncount = 3\n[controller]\nresilience_f = 0",
            "name = \"x\"\n[robots]\ncount = 6\n[comms]\ntopology = \"ring\"\n[controller]\nkind = \"esc\"",
            "name = \"x\"\n[robots]\ncount = 6\n[comms]\ntopology = \"range\"",
        ] {
            assert!(notes(quiet).is_empty(), "{quiet}: {:?}", notes(quiet));
        }
        // F = 2 asks for five: seven in `all` hear six, five hear four.
        let f2 = |count: u32| {
            notes(&format!(
                "name = \"x\"\n[robots]\ncount = {count}\n[controller]\nresilience_f = 2"
            ))
        };
        assert!(f2(7).is_empty());
        assert_eq!(f2(5).len(), 1);
    }

    #[test]
    fn unknown_keys_are_refused() {
        assert!(toml::from_str::<Scenario>("name = \"x\"\n[robots]\ncuont = 3").is_err());
        assert!(toml::from_str::<Scenario>("name = \"x\"\nbogus = 1").is_err());
        let e = toml::from_str::<Scenario>(
            "name = \"x\"\n[[faults]]\nkind = \"kill\"\nrobot = 1\nat_s = 1.0\nwhen = 2",
        );
        assert!(e.is_err());
    }

    #[test]
    fn impossible_scenarios_name_the_key() {
        let check = |toml: &str, path: &str| {
            let p = parse(toml).problems();
            assert!(p.iter().any(|p| p.path == path), "{toml}: {p:?}");
        };
        check("name = \"x\"\n[robots]\ncount = 0", "robots.count");
        check("name = \"x\"\ndt_s = 0.0", "dt_s");
        check("name = \"x\"\ndt_s = -1.0", "dt_s");
        check("name = \"\"", "name");
        check(
            "name = \"x\"\n[[faults]]\nkind = \"kill\"\nrobot = 7\nat_s = 1.0",
            "faults[0].robot",
        );
        check(
            "name = \"x\"\n[robots]\ninit = \"explicit\"\ncount = 2\nposes = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]",
            "robots.poses[1]",
        );
        check(
            "name = \"x\"\n[robots]\ninit = \"explicit\"\ncount = 1\nposes = [[0.7, 0.3, 0.0]]\n[[obstacles]]\nkind = \"circle\"\ncenter = [0.7, 0.3]\nradius_m = 0.15",
            "robots.poses[0]",
        );
        check(
            "name = \"x\"\n[robots]\ncount = 40\ninit_box = [[0.0, 0.5], [0.0, 0.5]]",
            "robots.init_box",
        );
    }

    #[test]
    fn uniform_starts_are_seeded_and_respect_separation_and_obstacles() {
        let mut s = parse(
            "name = \"x\"\n[robots]\ncount = 7\n[[obstacles]]\nkind = \"rect\"\nmin = [-0.5, -0.5]\nmax = [0.5, 0.5]",
        );
        let a = s.start_states().unwrap();
        assert_eq!(a, s.start_states().unwrap());
        for (i, x) in a.iter().enumerate() {
            assert!(s.obstacles[0].signed_distance([x.pose[0], x.pose[1]]) >= s.robots.radius_m);
            assert!((-1.0..=1.0).contains(&x.speed));
            for y in &a[..i] {
                let d = ((x.pose[0] - y.pose[0]).powi(2) + (x.pose[1] - y.pose[1]).powi(2)).sqrt();
                assert!(d >= s.robots.min_start_separation_m);
            }
        }
        s.seed = 2;
        assert_ne!(a, s.start_states().unwrap());
    }

    #[test]
    fn resolving_fills_controller_defaults_and_fault_windows() {
        let s = parse(
            "name = \"x\"\nduration_s = 5.0\n[controller]\nkind = \"esc\"\ngain = 3.0\n[[faults]]\nkind = \"partition\"\ngroups = [[0], [1, 2]]\nfrom_s = 1.0",
        );
        let r = s.resolved();
        assert_eq!(r.controller.gain, Some(3.0));
        assert_eq!(r.controller.dither_omega, Some(20.0));
        match &r.faults[0] {
            Fault::Partition(p) => assert_eq!(p.to_s, Some(5.0)),
            f => panic!("{f:?}"),
        }
        let text = toml::to_string(&r).unwrap();
        assert_eq!(toml::from_str::<Scenario>(&text).unwrap(), r);
        // esc has no lamp form to resolve; nm-ssc's is on unless set to false.
        assert_eq!(r.controller.lamp_form, None);
        let nm = |extra: &str| {
            parse(&format!(
                "name = \"x\"\n[controller]\nkind = \"nm-ssc\"\n{extra}"
            ))
            .resolved()
            .controller
            .lamp_form
        };
        assert_eq!(nm(""), Some(true));
        assert_eq!(nm("lamp_form = false"), Some(false));
    }

    #[test]
    fn field_kinds_peak_at_the_source() {
        for kind in [FieldKind::Quadratic, FieldKind::Gaussian, FieldKind::Lamp] {
            let f = Field {
                kind,
                source: [1.0, -1.0],
                ..Field::default()
            };
            let peak = f.peak_value();
            for p in [[0.0, 0.0], [1.5, -1.0], [1.0, 0.0]] {
                assert!(f.value(p) < peak, "{kind:?}");
            }
        }
    }

    #[test]
    fn obstacle_distances_are_signed() {
        let c = Obstacle::Circle {
            center: [0.0, 0.0],
            radius_m: 1.0,
        };
        assert!((c.signed_distance([2.0, 0.0]) - 1.0).abs() < 1e-12);
        assert!(c.signed_distance([0.5, 0.0]) < 0.0);
        let r = Obstacle::Rect {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        };
        assert!((r.signed_distance([2.0, 0.5]) - 1.0).abs() < 1e-12);
        assert!((r.signed_distance([2.0, 2.0]) - 2f64.sqrt()).abs() < 1e-12);
        assert!((r.signed_distance([0.5, 0.6]) + 0.4).abs() < 1e-12);
        assert_eq!(r.closest_point([2.0, 0.5]), [1.0, 0.5]);
    }
}
