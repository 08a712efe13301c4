"""A minimal Service run by the real runtime, for the foundation tests.

It counts the odometry messages it received and echoes each one's seq and
v_left on ``telemetry/probe/echo``, so a test can see that valid messages keep
flowing while malformed ones are dropped.
"""

from shared.runtime import Input, Service, StepContext, main_for


class Probe(Service):
    name = "probe"
    inputs = {"sensor/odom": Input(required=True)}

    @classmethod
    def add_arguments(cls, parser):
        parser.add_argument("--label", default="probe", help="a free label echoed back (tests env layering)")

    def __init__(self, settings):
        super().__init__(settings)
        self.label = settings.args.label
        self.steps = 0

    def step(self, ctx: StepContext):
        self.steps += 1
        odom = ctx.inputs["sensor/odom"]
        out = {"label": self.label, "steps": self.steps, "fresh": ctx.fresh("sensor/odom"), "mode": ctx.mode}
        if odom is not None:
            out.update(odom_seq=odom["seq"], v_left=odom["v_left"])
        return {"telemetry/probe/echo": out}

    def health_extra(self):
        return {"probe_steps": self.steps}


if __name__ == "__main__":
    raise SystemExit(main_for(Probe))
