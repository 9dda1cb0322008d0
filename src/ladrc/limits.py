"""The stated limits on counts and sizes of the user's input, in one place (README, "What is invalid input").

Each is enforced by the code it protects (which re-exports it under the same name) and, for the
command-line options, when the command line is read (:mod:`ladrc.cli.options`): this module
imports nothing, so building the parser stays cheap.
"""

#: Controller samples a scenario may ask for (``duration / sample_time``); also the largest ``--decimate``.
MAX_SAMPLES = 10**9
MAX_DECIMATE = MAX_SAMPLES
#: ``sensors.delay_samples`` (and ``identify --max-delay``), samples; a delay must also be shorter than the run.
MAX_DELAY_SAMPLES = 1000
#: ``reference.ramp_time``, s (0, or from one sample_time to this).
MAX_RAMP_TIME = 1e9
#: ``analyze --poses`` and any coupled analysis along a reference (the safe excitation checks 20 poses per
#: joint window); the coupled loop's states (its eigenvalues cost ``states³`` per pose: about 0.3 s
#: at 600 states on one core; about 6000 states, a 1000-sample delay on six joints, took minutes and 2 GB).
MAX_POSES = 1000
MAX_LOOP_STATES = 600
#: ``tune --passes`` and ``tune --duration`` (s).
MAX_PASSES = 20
MAX_SEARCH_DURATION = 60.0
#: Samples of a study (``sweep.samples`` or ``--samples``, times its grid points); also ``--chunk-size``.
MAX_STUDY_SAMPLES = 1_000_000
#: ``--workers`` (local processes, the workers of a scheduler to wait for, tune's threads).
MAX_WORKERS = 1024
#: ``bench --repeat``.
MAX_REPEAT = 1000
#: ``identify --window`` (samples), ``--excite-duration`` (s per joint), ``--amplitude`` (rad).
MAX_WINDOW = 100_001
MAX_EXCITE_DURATION = 600.0
MAX_AMPLITUDE = 6.283185307179586  # 2π
#: Arrays and inline tables nested in a TOML file.
MAX_TOML_DEPTH = 32
#: A URDF: moving (revolute, continuous) joints, ``<joint>`` elements of any type, element nesting and count.
MAX_JOINTS = 64
MAX_URDF_JOINTS = 1000
MAX_URDF_DEPTH = 64
MAX_URDF_ELEMENTS = 200_000
