//! `esc`: the classic extremum-seeking baseline with forward-velocity tuning (Zhang, Arnold,
//! Ghods, Siranosian, Krstić, Systems & Control Letters 2007).
//!
//! θ' = ω0; washout ν_{k+1} = ν_k + β(J_k − ν_k) with β = 1 − e^{−hΔt}; ξ_k = J_k − ν_k;
//! v_k = sat(c ξ_k sin(ω_d t_k + φ_i) + a ω_d cos(ω_d t_k + φ_i)). No cooperation, no safety.
//! The forward dither moves the sensor back and forth by about a along the heading; the
//! demodulated washout output is then proportional to the gradient along the heading, and
//! the constant turn sweeps the heading round, so on average the robot drifts up the field.

use ipc_types::rng;

use super::{sat, Clock, Controller, Neighbour, Output, Params, Sense};

/// The ESC baseline.
#[derive(Debug, Clone)]
pub struct Esc {
    omega0: f64,
    a: f64,
    omega_d: f64,
    c: f64,
    h: f64,
    phase: f64,
    v_max: f64,
    omega_max: f64,
    init_speed: f64,
    /// Washout state ν; `None` until the first reading.
    nu: Option<f64>,
}

impl Esc {
    /// An ESC loop with the resolved tunables of `p`.
    pub fn new(p: &Params) -> Self {
        let t = p.cfg.tunables();
        Self {
            omega0: p.cfg.omega0,
            a: t.dither_amplitude,
            omega_d: t.dither_omega,
            c: t.gain,
            h: t.washout_h,
            phase: phase(p.seed, p.id),
            v_max: p.v_max,
            omega_max: p.omega_max,
            init_speed: p.init_speed,
            nu: None,
        }
    }
}

/// The per-robot dither phase φ_i, uniform in [0, 2π), seeded.
pub fn phase(seed: u64, id: u32) -> f64 {
    core::f64::consts::TAU * rng::uniform(seed, rng::stream::PHASE, id as u64, 0, 0)
}

impl Controller for Esc {
    fn step(&mut self, sense: &Sense<'_>, _neighbours: &[Neighbour], clock: &dyn Clock) -> Output {
        let j = sense.light_main;
        let omega = sat(self.omega0, self.omega_max);
        let Some(nu) = self.nu else {
            // The first reading starts the washout at rest, and the robot moves off at its
            // initial speed.
            self.nu = Some(j);
            return Output {
                v: sat(self.init_speed, self.v_max),
                omega,
                light: j,
                estimate: None,
            };
        };
        let xi = j - nu;
        let beta = 1.0 - (-self.h * sense.dt_s).exp();
        self.nu = Some(nu + beta * xi);
        let arg = self.omega_d * clock.now_s() + self.phase;
        let (s, c) = arg.sin_cos();
        let v = sat(self.c * xi * s + self.a * self.omega_d * c, self.v_max);
        Output {
            v,
            omega,
            light: j,
            estimate: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::FixedClock;
    use ipc_types::scenario::{ControllerCfg, ControllerKind};

    fn params(id: u32) -> Params {
        Params {
            id,
            robots: 1,
            seed: 3,
            radius_m: 0.05,
            v_max: 2.0,
            omega_max: 6.0,
            init_speed: 0.5,
            obstacles: Vec::new(),
            cfg: ControllerCfg {
                kind: ControllerKind::Esc,
                ..ControllerCfg::default()
            }
            .resolved(),
            topology: ipc_types::scenario::Topology::All,
        }
    }

    /// Closes the loop on an exact unicycle over a quadratic field, without IPC.
    fn run(seconds: f64, start: [f64; 3]) -> Vec<[f64; 3]> {
        let p = params(0);
        let mut esc = Esc::new(&p);
        let dt = 0.01;
        let mut pose = start;
        let mut path = vec![pose];
        for k in 0..(seconds / dt) as u64 {
            let t = k as f64 * dt;
            let j = 10.0 - pose[0] * pose[0] - pose[1] * pose[1];
            let sense = Sense {
                tick: k,
                dt_s: dt,
                light_main: j,
                light_ref: 0.0,
                pose,
                dead: &[],
                sensed: &[],
            };
            let out = esc.step(&sense, &[], &FixedClock(t));
            assert!(out.v.abs() <= p.v_max && out.omega.abs() <= p.omega_max);
            pose[0] += out.v * pose[2].cos() * dt;
            pose[1] += out.v * pose[2].sin() * dt;
            pose[2] += out.omega * dt;
            path.push(pose);
        }
        path
    }

    #[test]
    fn first_step_moves_off_at_the_initial_speed_and_turns_at_omega0() {
        let p = params(1);
        let mut esc = Esc::new(&p);
        let sense = Sense {
            tick: 0,
            dt_s: 0.01,
            light_main: 3.0,
            light_ref: 0.0,
            pose: [0.0; 3],
            dead: &[],
            sensed: &[],
        };
        let out = esc.step(&sense, &[], &FixedClock(0.0));
        assert_eq!(out.v, 0.5);
        assert_eq!(out.omega, 1.0);
        assert_eq!(out.estimate, None);
    }

    #[test]
    fn esc_climbs_a_quadratic_field_to_a_neighbourhood_of_the_source() {
        let path = run(60.0, [1.5, -1.5, 0.3]);
        let d = |p: &[f64; 3]| (p[0] * p[0] + p[1] * p[1]).sqrt();
        let start = d(&path[0]);
        let late: Vec<f64> = path[path.len() - 1000..].iter().map(d).collect();
        let mean_late = late.iter().sum::<f64>() / late.len() as f64;
        assert!(
            mean_late < 0.5 * start,
            "start {start}, late mean {mean_late}"
        );
    }

    #[test]
    fn the_dither_phase_differs_between_robots_and_is_seeded() {
        assert_ne!(phase(3, 0), phase(3, 1));
        assert_eq!(phase(3, 0), phase(3, 0));
        assert!((0.0..core::f64::consts::TAU).contains(&phase(9, 4)));
    }
}
