use super::*;
use fuzzyloop_control::family::gains_from;
use fuzzyloop_control::velocity::{VelocityEstimation, DEFAULT_ALPHA, DEFAULT_BETA};
use fuzzyloop_control::{BaselineParams, BoundEstimation, EstimatorParams, Gains, RobustParams};
use fuzzyloop_fls::Rule;
use fuzzyloop_plant::hil::DriveParams;
use fuzzyloop_plant::{
    ArmParams, ChainDynamics, ChainParams, DcMotorLuGre, JointFriction, MotorParams, SerialChain,
    TwoLinkArm, DEFAULT_DRIVE_LIMIT,
};
use fuzzyloop_trajectory::{FilterPoles, Reference};
use std::time::Duration;

fn err_of(toml_text: &str) -> String {
    Config::from_toml_str(toml_text).unwrap_err().to_string()
}

/// The paper run with the selected model's and law's tables made explicit, as a file without
/// keys is read (`Config::default()` leaves them absent: their defaults).
fn paper() -> Config {
    let mut c = Config::default();
    c.fill_model_defaults();
    c
}

/// The robust law's table of a config whose tables were filled in.
fn robust(c: &Config) -> &RobustParams {
    c.controller
        .robust
        .as_ref()
        .expect("[controller.robust] filled in for the selected law")
}

fn robust_mut(c: &mut Config) -> &mut RobustParams {
    c.controller
        .robust
        .as_mut()
        .expect("[controller.robust] filled in for the selected law")
}

#[test]
fn defaults_are_paper_md() {
    let c = paper();
    // An empty file is the paper run.
    assert_eq!(Config::from_toml_str("").unwrap(), c);
    assert_eq!(
        (c.timing.period, c.timing.duration, c.timing.substeps),
        (Duration::from_millis(1), Duration::from_secs(10), 10)
    );
    let r = robust(&c);
    assert_eq!((r.lambda[0], r.k[0]), (20.0, 0.1));
    assert_eq!((r.gamma1, r.sigma1, r.delta1), (2.0, 0.1, 0.1));
    assert_eq!(r.fls.nominal_weights, vec![vec![0.1, -0.1]]);
    let m = c.plant.motor.as_ref().unwrap();
    assert_eq!((m.inertia, m.friction.stiction), (0.0023, 0.34));
    assert_eq!(
        (
            c.trajectory.a,
            c.trajectory.b,
            c.trajectory.frequency.clone()
        ),
        (5.0, 20.0, JointValues::All(0.2))
    );
    assert_eq!(c.validate().unwrap(), vec![]);
    // Absent tables are their defaults: valid too.
    assert_eq!(Config::default().validate().unwrap(), vec![]);
    assert_eq!(c.periods(), 10_000);
}

/// `ValidConfig::default()` is valid by construction because this holds.
#[test]
fn defaults_are_valid() {
    let (v, w) = ValidConfig::new(Config::default()).unwrap();
    assert_eq!(w, vec![]);
    assert_eq!(v, ValidConfig::default());
    assert_eq!(ValidConfig::default().validate().unwrap(), vec![]);
    assert_eq!(
        Config::default().validated().unwrap(),
        ValidConfig::default()
    );
}

#[test]
fn round_trips_through_toml() {
    let mut c = paper();
    robust_mut(&mut c).k = vec![0.123456789012345];
    c.plant.motor.as_mut().unwrap().friction.sigma2 = 1.0 / 3.0;
    let back = Config::from_toml_str(&c.to_toml_string()).unwrap();
    assert_eq!(back, c);
}

#[test]
fn each_invalid_value_names_its_key() {
    let cases = [
        (
            "[controller.robust]\nlambda = [-20.0]",
            "controller.robust.lambda[0]",
        ),
        ("[controller.robust]\nk = [0.0]", "controller.robust.k[0]"),
        (
            "[controller.robust]\ngamma1 = -2.0",
            "controller.robust.gamma1",
        ),
        (
            "[controller.robust]\ngamma2 = 0.0",
            "controller.robust.gamma2",
        ),
        (
            "[controller.robust]\nsigma1 = 0.0",
            "controller.robust.sigma1",
        ),
        (
            "[controller.robust]\nsigma2 = -0.1",
            "controller.robust.sigma2",
        ),
        (
            "[controller.robust]\ndelta1 = 0.0",
            "controller.robust.delta1",
        ),
        (
            "[controller.robust]\ndelta2 = -1.0",
            "controller.robust.delta2",
        ),
        ("[timing]\nperiod = 0.0", "timing.period"),
        ("[timing]\nsubsteps = 0", "timing.substeps"),
        // The issue 14 probes: keys that set time or work in the real-time path.
        ("[timing]\nsubsteps = 20000", "timing.substeps"),
        ("[timing]\nperiod = 1e-9", "timing.period"),
        ("[timing]\nperiod = 5.0", "timing.period"),
        ("[timing]\nduration = 1e300", "timing.duration"),
        ("[timing]\nmax_substeps = 100000", "timing.max_substeps"),
        ("[rt]\nwatchdog_periods = 100000000", "rt.watchdog_periods"),
        ("[rt]\nconnect_timeout = 1e9", "rt.connect_timeout"),
        ("[ipc]\npeer_timeout = 0.0", "ipc.peer_timeout"),
        ("[ipc]\nlogger_buffer = 100000000", "ipc.logger_buffer"),
        (
            "[controller]\nmax_catch_up = 100000000",
            "controller.max_catch_up",
        ),
        (
            "[trajectory]\namplitude = [1e12]",
            "trajectory.amplitude[0]",
        ),
        ("[trajectory]\noffset = [-1e5]", "trajectory.offset[0]"),
        ("[plant.motor]\ninertia = nan", "plant.motor.inertia"),
        (
            "[plant.motor.friction]\nsigma0 = inf",
            "plant.motor.friction.sigma0",
        ),
        ("[controller.robust]\nrho0 = nan", "controller.robust.rho0"),
        ("[trajectory]\namplitude = [inf]", "trajectory.amplitude[0]"),
        (
            "[controller.robust.fls]\nnominal_weights = [[0.1, nan]]",
            "controller.robust.fls.nominal_weights[0][1]",
        ),
        (
            "[controller.robust]\nlambda = [20.0, 20.0]",
            "controller.robust.lambda",
        ),
        (
            "[controller.robust.fls]\nnominal_weights = [[0.1, -0.1, 0.0]]",
            "controller.robust.fls.nominal_weights[0]",
        ),
        (
            "[controller.robust.fls]\nwidths = [[0.05]]",
            "controller.robust.fls.widths",
        ),
        (
            "[plant]\ninitial_position = [0.0, 1.0]",
            "plant.initial_position",
        ),
        ("[ipc]\ninstance = \"a/b\"", "ipc.instance"),
        // Rules that live in the domain crates, mapped to their keys.
        (
            "[plant.motor.friction]\nstiction = 0.1",
            "plant.motor.friction.stiction",
        ),
        (
            "[plant.motor.friction]\nsigma1 = -1.0",
            "plant.motor.friction.sigma1",
        ),
        (
            "[plant]\ninitial_velocity = [nan]",
            "plant.initial_velocity[0]",
        ),
        (
            "[plant]\ninitial_bristle = [inf]",
            "plant.initial_bristle[0]",
        ),
        ("[controller]\nu_limit = [0.0]", "controller.u_limit[0]"),
        (
            "[controller]\nknown_inertia = [-1.0]",
            "controller.known_inertia[0]",
        ),
        (
            "[controller.robust]\nrho_w = -1.0",
            "controller.robust.rho_w",
        ),
        (
            "[controller.robust]\neps_n = nan",
            "controller.robust.eps_n",
        ),
        (
            "[controller.robust.fls]\nwidths = [[0.05], [0.0]]",
            "controller.robust.fls.widths[1][0]",
        ),
        (
            "[controller.robust.fls]\ncentres = [[nan], [0.05]]",
            "controller.robust.fls.centres[0][0]",
        ),
        (
            "[controller.robust.fls]\ncentres = []\nwidths = []\nnominal_weights = [[]]",
            "controller.robust.fls.centres",
        ),
        ("[trajectory]\na = 0.0", "trajectory.a"),
        ("[trajectory]\nb = nan", "trajectory.b"),
        ("[trajectory]\nfrequency = -1.0", "trajectory.frequency"),
        ("[trajectory]\nstep_time = nan", "trajectory.step_time"),
        ("[trajectory]\noffset = [nan]", "trajectory.offset[0]"),
        // New keys.
        ("[timing]\nmax_substeps = 5", "timing.max_substeps"),
        (
            "[timing]\nsubsteps = 20\nmax_substeps = 19",
            "timing.max_substeps",
        ),
        ("[plant]\ndrive_limit = [0.0]", "plant.drive_limit[0]"),
        ("[plant]\ndrive_limit = [nan]", "plant.drive_limit[0]"),
        ("[plant]\ndrive_limit = [-5.0]", "plant.drive_limit[0]"),
        ("[plant]\ndrive_limit = [5.0, 5.0]", "plant.drive_limit"),
        ("[controller]\nmax_catch_up = 0", "controller.max_catch_up"),
        // The other laws' tables are checked too when given, and when selected.
        (
            "[controller.baseline]\nlambda = [-20.0]",
            "controller.baseline.lambda[0]",
        ),
        (
            "[controller]\nlaw = \"baseline\"\n[controller.baseline]\nk = [0.1, 0.1]",
            "controller.baseline.k",
        ),
        // The motor's friction rule that relates two keys names both.
        (
            "[plant.motor.friction]\ncoulomb = 0.5",
            "plant.motor.friction.stiction",
        ),
    ];
    for (text, key) in cases {
        let msg = err_of(text);
        assert!(msg.contains(&format!("`{key}`")), "{text:?} gave {msg:?}");
    }
}

#[test]
fn new_keys_have_their_defaults_and_accept_legal_values() {
    let c = Config::default();
    assert_eq!(c.timing.max_substeps, 1000);
    assert_eq!(c.plant.drive_limit, vec![5.0]);
    assert_eq!(c.controller.max_catch_up, 1000);
    let c = Config::from_toml_str(
            "[timing]\nsubsteps = 20\nmax_substeps = 20\n[plant]\ndrive_limit = [7.5]\n[controller]\nmax_catch_up = 1\n",
        )
        .unwrap();
    assert_eq!(
        (
            c.timing.max_substeps,
            c.plant.drive_limit[0],
            c.controller.max_catch_up
        ),
        (20, 7.5, 1)
    );
}

#[test]
fn defaults_are_built_from_the_domain_crates() {
    let c = paper();
    assert_eq!(c.plant.motor, Some(MotorParams::default()));
    c.plant.check_model().unwrap();
    assert_eq!(
        c.plant.initial_state::<1>().unwrap(),
        fuzzyloop_plant::InitialState::at_rest()
    );
    assert_eq!(c.plant.drive_limit::<1>().unwrap(), [DEFAULT_DRIVE_LIMIT]);
    let r = robust(&c);
    assert_eq!(gains_from::<1>(&r.lambda, &r.k).unwrap(), Gains::default());
    assert_eq!(r.estimator_params().unwrap(), EstimatorParams::default());
    c.controller.check_law::<1>(LawKind::Robust).unwrap();
    // The baseline's defaults are the same gains (like with like in `sim --controller both`).
    let b = BaselineParams::default();
    assert_eq!(gains_from::<1>(&b.lambda, &b.k).unwrap(), Gains::default());
    c.controller.check_law::<1>(LawKind::Baseline).unwrap();
    assert_eq!(
        c.controller.output_limit::<1>().unwrap()[0],
        law_defaults::U_LIMIT
    );
    let mut known = r.clone();
    known.bounds = BoundsKind::Known;
    assert_eq!(
        known.bound_estimation().unwrap(),
        BoundEstimation::known_defaults()
    );
    assert_eq!(
        r.fls.rules::<1>().unwrap(),
        law_defaults::FLS_RULES.to_vec()
    );
    let w0 = r.fls.nominal_weights::<1>().unwrap();
    assert_eq!(
        (w0[(0, 0)], w0[(0, 1)], w0[(0, 2)]),
        (
            law_defaults::NOMINAL_WEIGHTS[0],
            law_defaults::NOMINAL_WEIGHTS[1],
            0.0
        )
    );
    assert_eq!(c.trajectory.poles().unwrap(), FilterPoles::default());
    assert_eq!(
        c.trajectory.references::<1>().unwrap(),
        [Reference::default()]
    );
    // The controller's known model: the plant's J unless controller.known_inertia is given.
    let known = <DcMotorLuGre as fuzzyloop_plant::PlantModel<1>>::nominal(
        c.plant.motor.as_ref().unwrap(),
        &c.nominal_spec(),
    )
    .unwrap();
    assert_eq!(known.inertia[0], 0.0023);
    assert_eq!(to_seconds(c.timing.period), law_defaults::PERIOD);
    assert_eq!(c.timing.substeps, fuzzyloop_plant::DEFAULT_SUBSTEPS);
    assert_eq!(c.timing.max_substeps, fuzzyloop_plant::DEFAULT_MAX_SUBSTEPS);
}

#[test]
fn default_toml_is_the_documented_schema() {
    // `fuzzyloop config print` without a file. A change here changes every user's view
    // of the schema: make it on purpose.
    let expected = r#"[timing]
period = 0.001
duration = 10.0
substeps = 10
max_substeps = 1000

[plant]
model = "dc_motor_lugre"
initial_position = [0.0]
initial_velocity = [0.0]
initial_bristle = [0.0]
drive_limit = [5.0]

[plant.sensor]
counts_per_rev = 0
position_noise = 0.0
velocity = "tachometer"
velocity_noise = 0.0
seed = 1

[plant.drive]
slew_rate = 0.0
current_lag = 0.0
delay_periods = 0

[plant.motor]
inertia = 0.0023

[plant.motor.friction]
sigma0 = 260.0
sigma1 = 0.6
sigma2 = 0.012
coulomb = 0.28
stiction = 0.34
stribeck_velocity = 0.01

[controller]
law = "robust"
u_limit = [5.0]
known_inertia = []
known_model = "nominal"
max_catch_up = 1000

[controller.velocity]
estimator = "measured"
alpha = 0.84
beta = 0.36

[controller.robust]
lambda = [20.0]
k = [0.1]
bounds = "adaptive"
gamma1 = 2.0
gamma2 = 2.0
sigma1 = 0.1
sigma2 = 0.1
delta1 = 0.1
delta2 = 0.1
rho0 = 0.0
eps0 = 0.0
rho_w = 0.5
eps_n = 0.5
freeze_adaptation_on_miss = true

[controller.robust.fls]
structure = "grid"
input = "velocity"
centres = [[0.05], [-0.05]]
widths = [[0.05], [0.05]]
nominal_weights = [[0.1, -0.1]]

[trajectory]
a = 5.0
b = 20.0
reference = "sine"
amplitude = [1.0]
frequency = 0.2
offset = [0.0]
phase = 0.0
step_time = 0.0
chirp_end_frequency = 0.0
chirp_duration = 0.0

[rt]
plant_priority = 80
controller_priority = 79
bridge_priority = 70
plant_cpu = 0
controller_cpu = 1
lock_memory = true
require = false
watchdog_periods = 10
connect_timeout = 5.0
cpu_dma_latency_us = "off"
wait = "event"
spin_window = 0.0001
spin_lead = 0.00002

[ipc]
instance = "fuzzyloop"
logger_buffer = 1024
peer_timeout = 0.5
on_plant_loss = "exit"

[logging]
dir = "runs"
rotate_size = 268435456
rotate_interval = 0.0
format = "both"
"#;
    assert_eq!(ValidConfig::default().to_toml_string(), expected);
    // The same text as an empty file's, and it reads back to the same config.
    assert_eq!(
        Config::from_toml_str("").unwrap().to_toml_string(),
        expected
    );
    assert_eq!(
        Config::from_toml_str(expected).unwrap(),
        *ValidConfig::default()
    );
}

/// The latency keys of issue 10: PM QoS off or µs, the wait strategy, the spin bounds,
/// spin on a shared CPU refused, the retired busy_wait named, and a round trip.
#[test]
fn latency_keys() {
    let c = Config::from_toml_str(
            "[rt]\ncontroller_cpu = 1\ncpu_dma_latency_us = 0\nwait = \"spin\"\nspin_window = \"50us\"\nspin_lead = \"10us\"\n",
        )
        .unwrap();
    assert_eq!(c.rt.cpu_dma_latency_us, CpuDmaLatency::Us(0));
    assert_eq!(c.rt.wait, WaitMode::Spin);
    assert_eq!(c.rt.spin_window, Duration::from_micros(50));
    assert_eq!(c.rt.spin_lead, Duration::from_micros(10));
    let back = Config::from_toml_str(&c.to_toml_string()).unwrap();
    assert_eq!(back, c);
    let off = Config::from_toml_str("[rt]\ncpu_dma_latency_us = \"off\"\n").unwrap();
    assert_eq!(off.rt.cpu_dma_latency_us, CpuDmaLatency::Off);
    assert_eq!(Config::default().rt.cpu_dma_latency_us, CpuDmaLatency::Off);
    assert_eq!(Config::default().rt.wait, WaitMode::Event);
    let err = |toml: &str| Config::from_toml_str(toml).unwrap_err().to_string();
    assert!(err("[rt]\ncpu_dma_latency_us = -1\n").contains("cpu_dma_latency_us"));
    assert!(err("[rt]\ncpu_dma_latency_us = \"fast\"\n").contains("off"));
    assert!(err("[rt]\ncpu_dma_latency_us = 200000\n").contains("rt.cpu_dma_latency_us"));
    assert!(err("[rt]\nwait = \"yield\"\n").contains("wait"));
    let e = err("[rt]\nwait = \"spin\"\ncontroller_cpu = 1\nspin_window = \"600us\"\n");
    assert!(e.contains("rt.spin_window") && e.contains("0.0005"), "{e}");
    assert!(err("[rt]\nspin_window = 0\n").contains("rt.spin_window"));
    assert!(err("[rt]\nspin_lead = -1e-6\n").contains("rt.spin_lead"));
    let e = err("[rt]\nwait = \"spin\"\nplant_cpu = 1\ncontroller_cpu = 1\n");
    assert!(e.contains("rt.wait") && e.contains("share CPU 1"), "{e}");
    // Event waits on one CPU are fine.
    Config::from_toml_str("[rt]\nplant_cpu = 0\ncontroller_cpu = 0\n").unwrap();
    let e = err("[rt]\nbusy_wait = true\n");
    assert!(e.contains("rt.busy_wait") && e.contains("retired"), "{e}");
    let unpinned = Config::from_toml_str("[rt]\nwait = \"spin\"\ncontroller_cpu = -1\n").unwrap();
    assert!(unpinned.warnings().iter().any(|w| w.key == "rt.wait"));
}

/// Duration keys read numbers (seconds) and humantime strings alike, through the parser
/// the command line uses; a bare number string and a bad rotation are refused by key.
#[test]
fn durations_and_rotation_keys() {
    let c = Config::from_toml_str(
            "[timing]\nperiod = \"1ms\"\nduration = \"2.5s\"\n[rt]\nconnect_timeout = \"500ms\"\n[logging]\nrotate_interval = \"1h\"\nrotate_size = 65536\n",
        )
        .unwrap();
    assert_eq!(c.timing.period, Duration::from_millis(1));
    assert_eq!(c.timing.duration, Duration::from_millis(2500));
    assert_eq!(c.rt.connect_timeout, Duration::from_millis(500));
    assert_eq!(c.logging.rotate_interval, Duration::from_secs(3600));
    assert_eq!(c.logging.rotate_size, 65536);
    // Written back as seconds, read again to the same config.
    let text = c.to_toml_string();
    assert!(
        text.contains("period = 0.001\n") && text.contains("duration = 2.5\n"),
        "{text}"
    );
    assert_eq!(Config::from_toml_str(&text).unwrap(), c);
    // Numbers are seconds, integers too; the two forms give the same nanoseconds.
    for (number, string) in [
        ("[timing]\nduration = 3\n", "[timing]\nduration = \"3s\"\n"),
        (
            "[timing]\nperiod = 0.00025\n",
            "[timing]\nperiod = \"250us\"\n",
        ),
        (
            "[ipc]\npeer_timeout = 0.5\n",
            "[ipc]\npeer_timeout = \"500ms\"\n",
        ),
        ("[rt]\nspin_lead = 2e-5\n", "[rt]\nspin_lead = \"20us\"\n"),
    ] {
        let (a, b) = (
            Config::from_toml_str(number).unwrap(),
            Config::from_toml_str(string).unwrap(),
        );
        assert_eq!(a, b, "{number} vs {string}");
    }
    assert_eq!(parse_duration("100us"), Ok(Duration::from_micros(100)));
    let bare = parse_duration("5").unwrap_err();
    assert!(bare.contains("give a unit"), "{bare}");
    let e = Config::from_toml_str("[timing]\nperiod = \"fast\"\n").unwrap_err();
    assert!(e.to_string().contains("period"), "{e}");
    // Negative, NaN, infinite and unitless-string spans are refused by the parser, naming
    // the key and saying what is accepted.
    for (text, key, why) in [
        ("[timing]\nperiod = -1e-3\n", "timing.period", "negative"),
        (
            "[ipc]\npeer_timeout = nan\n",
            "ipc.peer_timeout",
            "not a duration",
        ),
        (
            "[rt]\nconnect_timeout = inf\n",
            "rt.connect_timeout",
            "not a duration",
        ),
        (
            "[logging]\nrotate_interval = -1\n",
            "logging.rotate_interval",
            "negative",
        ),
        (
            "[rt]\nspin_window = \"100\"\n",
            "rt.spin_window",
            "give a unit",
        ),
        (
            "[timing]\nduration = 1e300\n",
            "timing.duration",
            "too long",
        ),
        ("[timing]\nperiod = true\n", "timing.period", "\"1ms\""),
    ] {
        let e = err_of(text);
        assert!(e.contains(key) && e.contains(why), "{text}: {e}");
    }
    let c = Config::from_toml_str("[logging]\nformat = \"csv\"\n").unwrap();
    assert_eq!(c.logging.log_format().unwrap(), LogFormat::Csv);
    assert_eq!(
        Config::default().logging.log_format().unwrap(),
        LogFormat::Both
    );
    let e = Config::from_toml_str("[logging]\nformat = \"parquet\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("logging.format") && e.contains("parquet") && e.contains("\"both\""),
        "{e}"
    );
    let e = Config::from_toml_str("[logging]\nrotate_size = 100\n").unwrap_err();
    assert!(
        e.to_string().contains("logging.rotate_size") && e.to_string().contains("100"),
        "{e}"
    );
}

#[test]
fn hil_keys_are_validated_with_key_value_and_rule() {
    for (toml, key, rule) in [
        (
            "[plant.sensor]\nposition_noise = -1e-3",
            "plant.sensor.position_noise",
            ">= 0",
        ),
        (
            "[plant.sensor]\nvelocity_noise = nan",
            "plant.sensor.velocity_noise",
            ">= 0",
        ),
        (
            "[plant.drive]\nslew_rate = -1.0",
            "plant.drive.slew_rate",
            ">= 0",
        ),
        (
            "[plant.drive]\ncurrent_lag = inf",
            "plant.drive.current_lag",
            ">= 0",
        ),
        (
            "[plant.drive]\ndelay_periods = 65",
            "plant.drive.delay_periods",
            "at most 64",
        ),
        (
            "[controller.velocity]\nalpha = 2.5",
            "controller.velocity.alpha",
            "(0, 2)",
        ),
        (
            "[controller.velocity]\nalpha = 0.5\nbeta = 3.5",
            "controller.velocity.beta",
            "4 - 2*alpha",
        ),
        (
            "[plant.sensor]\nvelocity = \"none\"",
            "controller.velocity.estimator",
            "sends no velocity",
        ),
    ] {
        let e = Config::from_toml_str(toml).unwrap_err().to_string();
        assert!(
            e.contains(&format!("`{key}`")) && e.contains(rule),
            "{toml}: {e}"
        );
    }
    let mut c = Config::default();
    c.plant.sensor.seed = u64::MAX;
    let e = c.validate().unwrap_err().to_string();
    assert!(
        e.contains("plant.sensor.seed") && e.contains("18446744073709551615"),
        "{e}"
    );
    // A valid HIL config round-trips through `config print`.
    let text = "[plant.sensor]\ncounts_per_rev = 4096\nposition_noise = 1e-4\nvelocity = \"none\"\nseed = 7\n[plant.drive]\nslew_rate = 500.0\ncurrent_lag = 5e-4\ndelay_periods = 2\n[controller.velocity]\nestimator = \"alpha_beta\"\n";
    let c = Config::from_toml_str(text).unwrap();
    assert_eq!(
        c.plant.sensor_params().unwrap().step(),
        Some(core::f64::consts::TAU / 4096.0)
    );
    assert_eq!(c.plant.drive_params().unwrap().delay_periods, 2);
    assert!(matches!(
        c.controller.velocity_estimation().unwrap(),
        Some(VelocityEstimation::AlphaBeta { alpha, beta }) if alpha == DEFAULT_ALPHA && beta == DEFAULT_BETA
    ));
    assert_eq!(Config::from_toml_str(&c.to_toml_string()).unwrap(), c);
    // Off by default: the paper run.
    let d = Config::default();
    assert!(!d.plant.sensor_params().unwrap().is_active());
    assert_eq!(d.plant.drive_params().unwrap(), DriveParams::default());
    assert_eq!(d.controller.velocity_estimation().unwrap(), None);
}

#[test]
fn warns_when_the_drive_limit_is_below_the_output_limit() {
    let mut c = Config::default();
    c.plant.drive_limit = vec![2.0];
    let w = c.validate().unwrap();
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!(w[0].key, "plant.drive_limit[0]");
    assert!(w[0].message.contains("controller.u_limit[0]"), "{}", w[0]);
    c.plant.drive_limit = vec![5.0];
    assert_eq!(c.validate().unwrap(), vec![]);
}

#[test]
fn valid_config_is_validated_once() {
    let (v, w) = ValidConfig::new(Config::default()).unwrap();
    assert!(w.is_empty());
    assert_eq!(v.periods(), 10_000);
    // The same config, its selected tables made explicit.
    assert_eq!(v.into_inner(), paper());
    let mut bad = paper();
    robust_mut(&mut bad).delta1 = 0.0;
    let e = ValidConfig::new(bad.clone()).unwrap_err();
    assert!(e.to_string().contains("`controller.robust.delta1`"), "{e}");
    let e = bad.validated().unwrap_err();
    assert!(e.to_string().contains("`controller.robust.delta1`"), "{e}");
    // A change to a valid config is validated again.
    let e = ValidConfig::default()
        .modified(|c| c.controller.robust.as_mut().unwrap().lambda = vec![-1.0])
        .unwrap_err();
    assert!(
        e.to_string().contains("`controller.robust.lambda[0]`"),
        "{e}"
    );
    let base = ValidConfig::default().with_law(LawKind::Baseline).unwrap();
    assert_eq!(base.controller.law, LawKind::Baseline);
    assert_eq!(base.controller.baseline, Some(BaselineParams::default()));
}

#[test]
fn unknown_keys_are_rejected_by_name() {
    let msg = err_of("[controller]\ndelta3 = 0.1");
    assert!(msg.contains("delta3"), "{msg}");
    let msg = err_of("[controller.robust]\ndelta3 = 0.1");
    assert!(msg.contains("delta3"), "{msg}");
    let msg = err_of("[plant.motor]\nstiction = 0.1");
    assert!(msg.contains("stiction"), "{msg}");
    let msg = err_of("[plantt]\ninertia = 1.0");
    assert!(msg.contains("plantt"), "{msg}");
}

const ARM: &str = "[plant]\nmodel = \"two_link_arm\"\ninitial_position = [0.0, 0.0]\ninitial_velocity = [0.0, 0.0]\ninitial_bristle = [0.0, 0.0]\ndrive_limit = [20.0, 5.0]\n[controller]\nu_limit = [20.0, 5.0]\n[controller.robust]\nlambda = [20.0, 20.0]\nk = [0.5, 0.1]\n[controller.robust.fls]\ncentres = [[0.05, 0.05], [-0.05, -0.05]]\nwidths = [[0.05, 0.05], [0.05, 0.05]]\nnominal_weights = [[0.1, -0.1], [0.1, -0.1]]\n[trajectory]\namplitude = [0.5, 0.5]\noffset = [0.0, 0.0]\n";

#[test]
fn arm_defaults_are_the_plant_crates() {
    let c = Config::from_toml_str(ARM).unwrap();
    assert_eq!(c.dof(), 2);
    assert_eq!(c.plant.arm, Some(ArmConfig::default()));
    assert_eq!(c.plant.motor, None);
    let arm = c.plant.arm.as_ref().unwrap();
    assert_eq!(
        arm.params(&c.plant.initial_state::<2>().unwrap()).unwrap(),
        ArmParams::default()
    );
    // Exact model unless model_error is given.
    let known = |c: &Config| {
        <TwoLinkArm as fuzzyloop_plant::PlantModel<2>>::nominal(
            c.plant.arm.as_ref().unwrap(),
            &c.nominal_spec(),
        )
        .unwrap()
        .dynamics
    };
    assert_eq!(known(&c), ArmParams::default().dynamics);
    let mut off = c.clone();
    off.controller.model_error = Some(0.2);
    assert_eq!(known(&off), ArmParams::default().dynamics.scaled(1.2));
    // Printed with its [plant.arm] table; read back, the same config.
    let text = off.to_toml_string();
    assert!(
        text.contains("[plant.arm]") && text.contains("[[plant.arm.friction]]"),
        "{text}"
    );
    assert_eq!(Config::from_toml_str(&text).unwrap(), off);
    // A viscous + Coulomb joint.
    let vc = Config::from_toml_str(&format!(
            "{ARM}[plant.arm]\n[[plant.arm.friction]]\nkind = \"lugre\"\n[[plant.arm.friction]]\nkind = \"viscous_coulomb\"\nviscous = 0.01\ncoulomb = 0.1\n"
        ))
        .unwrap();
    assert_eq!(
        vc.plant
            .arm
            .as_ref()
            .unwrap()
            .params(&vc.plant.initial_state::<2>().unwrap())
            .unwrap()
            .friction[1],
        JointFriction::ViscousCoulomb {
            viscous: 0.01,
            coulomb: 0.1
        }
    );
}

#[test]
fn arm_errors_name_their_keys() {
    let cases = [
            ("[plant.arm]\nmass = [6.5, -1.0]", "plant.arm.mass[1]"),
            ("[plant.arm]\nlength = [0.0, 0.26]", "plant.arm.length[0]"),
            ("[plant.arm]\ninertia = [0.1, nan]", "plant.arm.inertia[1]"),
            ("[plant.arm]\ncom_distance = [inf, 0.02]", "plant.arm.com_distance[0]"),
            ("[plant.arm]\ngravity = -9.81", "plant.arm.gravity"),
            ("[plant.arm]\nmass = [1.0]", "plant.arm.mass"),
            (
                "[plant.arm]\n[[plant.arm.friction]]\nkind = \"lugre\"",
                "plant.arm.friction",
            ),
            (
                "[plant.arm]\n[[plant.arm.friction]]\n[[plant.arm.friction]]\nstiction = 0.1",
                "plant.arm.friction[1].stiction",
            ),
            (
                "[plant.arm]\n[[plant.arm.friction]]\nsigma0 = 0.0\n[[plant.arm.friction]]",
                "plant.arm.friction[0].sigma0",
            ),
            (
                "[plant.arm]\n[[plant.arm.friction]]\n[[plant.arm.friction]]\nkind = \"viscous_coulomb\"\nviscous = -1.0",
                "plant.arm.friction[1].viscous",
            ),
        ];
    for (extra, key) in cases {
        let text = format!("{ARM}{extra}\n");
        let msg = err_of(&text);
        assert!(msg.contains(&format!("`{key}`")), "{extra:?} gave {msg:?}");
    }
    let msg = err_of(&ARM.replace(
        "initial_velocity = [0.0, 0.0]",
        "initial_velocity = [0.0, nan]",
    ));
    assert!(msg.contains("`plant.initial_velocity[1]`"), "{msg}");
    let msg = err_of(&ARM.replace("lambda = [20.0, 20.0]", "lambda = [20.0]"));
    assert!(
        msg.contains("`controller.robust.lambda`") && msg.contains("n = 2"),
        "{msg}"
    );
    let msg = err_of(&ARM.replace("[controller]\n", "[controller]\nmodel_error = -1.0\n"));
    assert!(msg.contains("`controller.model_error`"), "{msg}");
    let msg = err_of(&ARM.replace(
        "[controller]\n",
        "[controller]\nknown_inertia = [1.0, 1.0]\n",
    ));
    assert!(msg.contains("`controller.known_inertia`"), "{msg}");
    // Only the selected model's table may be given.
    let msg = err_of(&format!("{ARM}[plant.motor]\ninertia = 0.0023\n"));
    assert!(
        msg.contains("`plant.motor`") && msg.contains("two_link_arm"),
        "{msg}"
    );
    // The motor has no model_error.
    let msg = err_of("[controller]\nmodel_error = 0.2");
    assert!(msg.contains("`controller.model_error`"), "{msg}");
}

#[test]
fn per_joint_frequency_and_phase_scalar_or_list_are_validated_and_printed() {
    // A scalar applies to every joint (old files stay valid); a list has one per joint.
    let base = "[plant]\nmodel = \"two_link_arm\"\ninitial_position = [0.0, 0.0]\ninitial_velocity = [0.0, 0.0]\ninitial_bristle = [0.0, 0.0]\ndrive_limit = [20.0, 5.0]\n[controller]\nu_limit = [20.0, 5.0]\n[controller.robust]\nlambda = [20.0, 20.0]\nk = [0.5, 0.1]\n[controller.robust.fls]\ncentres = [[0.05, 0.05], [-0.05, -0.05]]\nwidths = [[0.05, 0.05], [0.05, 0.05]]\nnominal_weights = [[0.1, -0.1], [0.1, -0.1]]\n[trajectory]\namplitude = [0.5, 0.5]\noffset = [0.0, 0.0]\n";
    let c = Config::from_toml_str(&format!("{base}frequency = 0.3\nphase = 1.0\n")).unwrap();
    let r = c.trajectory.references::<2>().unwrap();
    for rj in r {
        assert_eq!(
            rj,
            Reference::Sine {
                amplitude: 0.5,
                frequency: 0.3,
                offset: 0.0,
                phase: 1.0
            }
        );
    }
    let c = Config::from_toml_str(&format!(
        "{base}frequency = [0.2, 0.4]\nphase = [0.0, 2.5]\n"
    ))
    .unwrap();
    let r = c.trajectory.references::<2>().unwrap();
    assert!(
        matches!(r[1], Reference::Sine { frequency, phase, .. } if frequency == 0.4 && phase == 2.5)
    );
    let printed = c.to_toml_string();
    assert!(
        printed.contains("frequency = [0.2, 0.4]") && printed.contains("phase = [0.0, 2.5]"),
        "{printed}"
    );
    assert_eq!(Config::from_toml_str(&printed).unwrap(), c);
    // Errors name the key (and the joint for a list), the value and the rule.
    let e = err_of(&format!("{base}frequency = [0.2, -0.4]\n"));
    assert!(
        e.contains("`trajectory.frequency[1]` = -0.4") && e.contains(">= 0"),
        "{e}"
    );
    let e = err_of(&format!("{base}frequency = [0.2]\n"));
    assert!(
        e.contains("`trajectory.frequency`") && e.contains("one value per joint"),
        "{e}"
    );
    let e = err_of(&format!("{base}phase = nan\n"));
    assert!(
        e.contains("`trajectory.phase` = NaN") && e.contains("finite"),
        "{e}"
    );
    let e = err_of(&format!("{base}phase = [0.0, inf]\n"));
    assert!(e.contains("`trajectory.phase[1]`"), "{e}");
}

#[test]
fn fls_structure_and_input_keys() {
    let base = "[plant]\nmodel = \"two_link_arm\"\ninitial_position = [0.0, 0.0]\ninitial_velocity = [0.0, 0.0]\ninitial_bristle = [0.0, 0.0]\ndrive_limit = [20.0, 5.0]\n[controller]\nu_limit = [20.0, 5.0]\n[controller.robust]\nlambda = [20.0, 20.0]\nk = [0.5, 0.1]\n[trajectory]\namplitude = [0.5, 0.5]\noffset = [0.0, 0.0]\n[controller.robust.fls]\nnominal_weights = [[0.1, -0.1], [0.1, -0.1]]\n";
    // per_joint on q̇: rule l of joint j is centres[l][j].
    let c = Config::from_toml_str(&format!("{base}structure = \"per_joint\"\ncentres = [[0.05, 0.07], [-0.05, -0.07]]\nwidths = [[0.05, 0.06], [0.05, 0.06]]\n")).unwrap();
    let b = robust(&c).fls.per_joint_basis::<2, 1>().unwrap();
    assert_eq!(
        b.joint(1).rules(),
        &[
            Rule::new([0.07], [0.06]).unwrap(),
            Rule::new([-0.07], [0.06]).unwrap()
        ]
    );
    // per_joint on (q, q̇): lists are [q1, q2, q̇1, q̇2]; joint 1 reads entries 1 and 3.
    let c = Config::from_toml_str(&format!("{base}structure = \"per_joint\"\ninput = \"position_velocity\"\ncentres = [[0.0, 0.1, 0.05, 0.07], [0.0, -0.1, -0.05, -0.07]]\nwidths = [[1.0, 2.0, 0.05, 0.06], [1.0, 2.0, 0.05, 0.06]]\n")).unwrap();
    let b = robust(&c).fls.per_joint_basis::<2, 2>().unwrap();
    assert_eq!(
        b.joint(1).rules()[1],
        Rule::new([-0.1, -0.07], [2.0, 0.06]).unwrap()
    );
    // A bad width is named at its place in the file.
    let e = err_of(&format!("{base}structure = \"per_joint\"\ninput = \"position_velocity\"\ncentres = [[0.0, 0.1, 0.05, 0.07], [0.0, -0.1, -0.05, -0.07]]\nwidths = [[1.0, 2.0, 0.05, 0.06], [1.0, 2.0, 0.05, 0.0]]\n"));
    assert!(
        e.contains("`controller.robust.fls.widths[1][3]` = 0.0"),
        "{e}"
    );
    let e = err_of(&format!("{base}structure = \"per_joint\"\ninput = \"position_velocity\"\ncentres = [[0.05, 0.07], [-0.05, -0.07]]\nwidths = [[0.05, 0.06], [0.05, 0.06]]\n"));
    assert!(
        e.contains("`controller.robust.fls.centres[0]`") && e.contains("4 inputs"),
        "{e}"
    );
    // No whole-vector grid over (q, q̇).
    let e = err_of(&format!("{base}input = \"position_velocity\"\ncentres = [[0.0, 0.1, 0.05, 0.07], [0.0, 0.1, -0.05, -0.07]]\nwidths = [[1.0, 2.0, 0.05, 0.06], [1.0, 2.0, 0.05, 0.06]]\n"));
    assert!(
        e.contains("`controller.robust.fls.input`") && e.contains("per_joint"),
        "{e}"
    );
    let e = err_of(&format!("{base}structure = \"rows\"\n"));
    assert!(e.contains("structure"), "{e}");
}

#[test]
fn known_model_none_and_its_inertia_lower_bound() {
    // Absent: the plant's own m1 (the motor: plant.motor.inertia).
    let c = Config::from_toml_str("[controller]\nknown_model = \"none\"\n").unwrap();
    assert_eq!(c.unmodelled_inertia_lower_bound().unwrap(), 0.0023);
    let c = Config::from_toml_str(
        "[controller]\nknown_model = \"none\"\ninertia_lower_bound = 0.002\n",
    )
    .unwrap();
    assert_eq!(c.unmodelled_inertia_lower_bound().unwrap(), 0.002);
    assert!(c.to_toml_string().contains("inertia_lower_bound = 0.002"));
    let e = err_of("[controller]\nknown_model = \"none\"\ninertia_lower_bound = -1.0\n");
    assert!(
        e.contains("`controller.inertia_lower_bound` = -1.0") && e.contains("> 0"),
        "{e}"
    );
    let e = err_of("[controller]\ninertia_lower_bound = 0.002\n");
    assert!(
        e.contains("`controller.inertia_lower_bound`") && e.contains("none"),
        "{e}"
    );
    let e = err_of("[controller]\nknown_model = \"none\"\nknown_inertia = [0.003]\n");
    assert!(
        e.contains("`controller.known_inertia`") && e.contains("nominal"),
        "{e}"
    );
}

#[test]
fn chain_defaults_and_errors_name_their_keys() {
    let six = |v: &str| format!("[{v}, {v}, {v}, {v}, {v}, {v}]");
    let base = format!("[plant]\nmodel = \"serial_chain\"\ninitial_position = {z}\ninitial_velocity = {z}\ninitial_bristle = {z}\ndrive_limit = {d}\n[controller]\nu_limit = {d}\n[controller.robust]\nlambda = {l}\nk = {k}\n[controller.robust.fls]\nstructure = \"per_joint\"\ncentres = [{p}, {n}]\nwidths = [{w}, {w}]\nnominal_weights = [[0.1, -0.1], [0.1, -0.1], [0.1, -0.1], [0.1, -0.1], [0.1, -0.1], [0.1, -0.1]]\n[trajectory]\namplitude = {a}\noffset = {z}\n",
            z = six("0.0"), d = six("10.0"), l = six("20.0"), k = six("0.1"), p = six("0.05"), n = six("-0.05"), w = six("0.05"), a = six("0.3"));
    let c = Config::from_toml_str(&base).unwrap();
    assert_eq!(c.dof(), 6);
    assert_eq!(
        c.plant
            .chain
            .as_ref()
            .unwrap()
            .params(&c.plant.initial_state::<6>().unwrap())
            .unwrap(),
        ChainParams::default()
    );
    // Filled in, so config print shows it and round-trips.
    let mut filled: Config = toml::from_str(&base).unwrap();
    assert_eq!(filled.plant.chain, None);
    filled.fill_model_defaults();
    assert_eq!(filled.plant.chain, Some(ChainConfig::default()));
    assert_eq!(
        Config::from_toml_str(&filled.to_toml_string()).unwrap(),
        filled
    );
    for (extra, key) in [
        ("[plant.chain]\ncoupling = 1.0\n", "plant.chain.coupling"),
        (
            "[plant.chain]\ninertia = [0.1, 0.1, 0.1, 0.1, 0.0, 0.1]\n",
            "plant.chain.inertia[4]",
        ),
        (
            "[plant.chain]\ngravity_torque = [1.0]\n",
            "plant.chain.gravity_torque",
        ),
    ] {
        let e = err_of(&format!("{base}{extra}"));
        assert!(e.contains(&format!("`{key}`")), "{extra}: {e}");
    }
    let e = err_of(&base.replace(
        "initial_velocity = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
        "initial_velocity = [0.0]",
    ));
    assert!(
        e.contains("`plant.initial_velocity`") && e.contains("n = 6"),
        "{e}"
    );
    // The nominal model is the plant's scaled by 1 + model_error.
    let c =
        Config::from_toml_str(&base.replace("[controller]\n", "[controller]\nmodel_error = 0.2\n"))
            .unwrap();
    let known = <SerialChain as fuzzyloop_plant::PlantModel<6>>::nominal(
        c.plant.chain.as_ref().unwrap(),
        &c.nominal_spec(),
    )
    .unwrap();
    assert_eq!(known.dynamics, ChainDynamics::default().scaled(1.2));
}

#[test]
fn warns_when_initial_gain_is_over_the_limit() {
    let mut c = paper();
    let r = robust_mut(&mut c);
    r.rho0 = 0.5;
    r.eps0 = 0.5;
    r.delta1 = 0.01;
    r.delta2 = 0.01;
    let w = c.validate().unwrap();
    assert_eq!(w.len(), 1);
    // Every key that enters the bound (any of them may be the one just changed).
    assert_eq!(
        w[0].key,
        "controller.robust.k, controller.robust.rho0, controller.robust.eps0, \
         controller.robust.delta1, controller.robust.delta2, timing.period"
    );
    assert!(
        w[0].message.contains("exceeds the discrete-time limit"),
        "{}",
        w[0]
    );
    assert_eq!(Config::default().validate().unwrap(), vec![]);
}

#[test]
fn per_joint_warning_counts_every_joints_basis() {
    // ‖ξ‖² reaches n = 2 with one basis per joint, 1 with a grid. The arm with its exact
    // model (limit 2·m1/Ts = 21.8), K = 0.5, ρ0 = 0.5, δ1 = 0.1, ε0 = 3, δ2 = 0.5: per joint
    // 0.5 + 0.25·2/0.1 + 9/0.5 = 23.5 (over), grid 0.5 + 2.5 + 18 = 21.0 (under).
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/arm.toml"
    ))
    .unwrap();
    let mut c = Config::from_toml_str(&text).unwrap();
    c.controller.model_error = None;
    let r = robust_mut(&mut c);
    r.rho0 = 0.5;
    r.delta1 = 0.1;
    r.eps0 = 3.0;
    r.delta2 = 0.5;
    let w = c.validate().unwrap();
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].message.contains("23.500"), "{}", w[0]);
    let fls = &mut robust_mut(&mut c).fls;
    fls.structure = FlsStructure::Grid;
    fls.centres = vec![vec![0.05, 0.05], vec![-0.05, -0.05]];
    assert_eq!(c.validate().unwrap(), vec![]);
}

/// A file written for the old layout is refused with the key's new place, not serde's bare
/// "unknown field" (migrate.rs).
#[test]
fn moved_keys_are_refused_naming_their_new_place() {
    for (text, old, new) in [
        (
            "[controller]\ngamma1 = 2.0",
            "controller.gamma1",
            "controller.robust.gamma1",
        ),
        (
            "[controller]\nlambda = [20.0]",
            "controller.lambda",
            "controller.robust.lambda",
        ),
        (
            "[controller.fls]\nwidths = [[0.05], [0.05]]",
            "controller.fls",
            "controller.robust.fls",
        ),
        (
            "[plant]\ninertia = 0.0023",
            "plant.inertia",
            "plant.motor.inertia",
        ),
        (
            "[plant]\nstiction = 0.34",
            "plant.stiction",
            "plant.motor.friction.stiction",
        ),
    ] {
        let e = err_of(text);
        assert!(
            e.contains(&format!("`{old}` has moved to `{new}")),
            "{text:?} gave {e:?}"
        );
    }
    // Through a file too, naming it.
    let dir = std::env::temp_dir().join(format!("fuzzyloop-config-moved-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("old.toml");
    std::fs::write(&path, "[controller]\ndelta1 = 0.1\n").unwrap();
    let e = Config::load(&path).unwrap_err().to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        e.contains("`controller.delta1` has moved to `controller.robust.delta1`")
            && e.contains("old.toml"),
        "{e}"
    );
}

/// The motor's Fs >= Fc rule names the key it refuses and the key it compares with.
#[test]
fn motor_friction_rule_names_both_keys() {
    let e = err_of("[plant.motor.friction]\ncoulomb = 0.5");
    assert!(
        e.contains("`plant.motor.friction.stiction` = 0.34")
            && e.contains("plant.motor.friction.coulomb (0.5)"),
        "{e}"
    );
}

#[test]
fn main_hardening_checks_hold_in_the_per_law_tables() {
    // Issue 24, item 6: the robust law's adaptation gains and δ are bounded, under their
    // table's keys.
    for (text, key) in [
        (
            "[controller.robust]\ngamma1 = 1e300\n",
            "controller.robust.gamma1",
        ),
        (
            "[controller.robust]\neps_n = -2e6\n",
            "controller.robust.eps_n",
        ),
        (
            "[controller.robust]\ndelta2 = 1e-12\n",
            "controller.robust.delta2",
        ),
        // Aliased: above 1/(2 Ts) = 500 Hz.
        ("[trajectory]\nfrequency = 501.0\n", "trajectory.frequency"),
        // Physical bounds of the plant, under the model's table.
        ("[plant.motor]\ninertia = 1e-30\n", "plant.motor.inertia"),
        (
            "[plant.motor.friction]\nsigma0 = 1e300\n",
            "plant.motor.friction.sigma0",
        ),
        (
            "[plant]\ninitial_velocity = [1e308]\n",
            "plant.initial_velocity[0]",
        ),
    ] {
        let e = err_of(text);
        assert!(e.contains(&format!("`{key}`")), "{text}: {e}");
    }
    assert!(err_of("[plant.motor]\ninertia = 1e-30\n").contains("physical bounds"));
    // Above 1/(20 Ts) but below Nyquist: a warning naming the key.
    let (_, w) =
        ValidConfig::new(Config::parse_toml("[trajectory]\nfrequency = 60.0\n", None).unwrap())
            .unwrap();
    assert!(w.iter().any(|w| w.key == "trajectory.frequency"), "{w:?}");
}

#[test]
fn a_file_value_error_names_the_file_and_line() {
    let text = "# c\n[controller.robust]\n# a comment\ndelta1 = 0.0\n";
    let e = ValidConfig::from_file_text(text, "f.toml").unwrap_err();
    assert!(
        matches!(e, ConfigError::InFile { line: Some(4), .. }),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("invalid config f.toml line 4: `controller.robust.delta1`"),
        "{e}"
    );
    // A type error names the dotted key.
    let e = err_of("[rt]\ncontroller_cpu = nan\n");
    assert!(e.contains("`rt.controller_cpu`"), "{e}");
}

#[test]
fn chirp_keys_are_checked_by_name() {
    let ok = "[timing]\nduration = 30.0\n[trajectory]\nreference = \"chirp\"\n\
              frequency = 0.2\nchirp_end_frequency = 20.0\nchirp_duration = 30.0\n";
    let c = Config::from_toml_str(ok).unwrap();
    assert_eq!(c.trajectory.reference, ReferenceKind::Chirp);
    let bad = ok.replace("chirp_end_frequency = 20.0", "chirp_end_frequency = 0.1");
    assert!(
        err_of(&bad).contains("trajectory.chirp_end_frequency"),
        "{}",
        err_of(&bad)
    );
    let bad = ok.replace("chirp_duration = 30.0", "chirp_duration = 0.0");
    assert!(err_of(&bad).contains("trajectory.chirp_duration"));
}

#[test]
fn the_bridge_stays_below_the_loops_priorities() {
    for text in [
        "[rt]\nbridge_priority = 79\n",
        "[rt]\nbridge_priority = 85\n",
        "[rt]\nplant_priority = 60\n",
    ] {
        let e = Config::from_toml_str(text).unwrap_err().to_string();
        assert!(e.contains("rt.bridge_priority"), "{text}: {e}");
    }
    // Below both, or normal scheduling for the bridge or the loop: accepted.
    for text in [
        "[rt]\nbridge_priority = 78\n",
        "[rt]\nbridge_priority = 0\n",
        "[rt]\nplant_priority = 0\ncontroller_priority = 0\n",
    ] {
        Config::from_toml_str(text).unwrap_or_else(|e| panic!("{text}: {e}"));
    }
}
