"""A gRPC fuzzer that knows nothing of the .proto: it discovers layup.v1.Planner by reflection and
sends every method requests built from the descriptors alone — random field values of every type
(extreme and non-finite numbers, huge, empty and control-character strings, unknown enum numbers,
long repeated fields, nested messages), half of them naming a real job (the example table job,
planned first), most job documents the table job with a few values changed, dropped or added — and Monitor streams of such observations, then of the plan's own observations
(forces, poses, predicted sheet as a cloud) with one to three fields changed. Every answer must be a response or a
status a client can act on (never UNKNOWN, INTERNAL, UNIMPLEMENTED, DATA_LOSS or UNAVAILABLE), a
Monitor stream must answer each observation with one decision, no accepted job may fail with an
internal error, and the server must stay healthy.

    python tests/python/grpc_fuzz.py PATH/TO/layup [SEED] [CASES_PER_METHOD]

Run by .ci/run in a virtualenv; exits non-zero on the first bad answer (printing the request).
"""

import json
import math
import os
import random
import struct
import sys
import time
import urllib.error
import urllib.request

import grpc
from google.protobuf import descriptor as gdesc
from google.protobuf import message_factory

import layup_server

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BAD = {
    grpc.StatusCode.UNKNOWN,
    grpc.StatusCode.INTERNAL,
    grpc.StatusCode.UNIMPLEMENTED,
    grpc.StatusCode.DATA_LOSS,
    grpc.StatusCode.UNAVAILABLE,
}
FD = gdesc.FieldDescriptor


def mutate_json(doc, rng, changes=None):
    """The JOB document with one to three values (or `changes`) replaced, keys dropped or junk
    keys added: most reach the job's validation deep inside, some stay valid and are planned."""
    doc = json.loads(json.dumps(doc))
    for _ in range(changes or rng.randrange(1, 4)):
        paths = []

        def walk(v, path):
            paths.append(path)
            if isinstance(v, dict):
                for k, c in v.items():
                    walk(c, path + [k])
            elif isinstance(v, list):
                for i, c in enumerate(v[:4]):
                    walk(c, path + [i])
        walk(doc, [])
        path = rng.choice(paths[1:])
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        last = path[-1]
        action = rng.random()
        if action < 0.15 and isinstance(parent, dict):
            del parent[last]
        elif action < 0.25 and isinstance(parent, dict):
            parent["fuzz_" + str(rng.randrange(100))] = 1
        else:
            parent[last] = rng.choice([
                None, True, 0, -1, 1e308, -1e308, 1e-320, 2**63, -2**70, 0.5, "", "x" * 300,
                [], [0], [[0, 0]], {}, {"a": 1}, [1e9, 1e9, 1e9], [math.pi] * 3,
                rng.uniform(-2, 2), rng.randrange(-5, 200)])
    return json.dumps(doc)


class Gen:
    def __init__(self, rng, job_ids, job_doc=None):
        self.rng = rng
        self.job_ids = job_ids
        self.job_doc = job_doc

    def string(self, name):
        r = self.rng
        if name.endswith("job_id") and self.job_ids and r.random() < 0.5:
            return r.choice(self.job_ids)
        if name == "job_json" and self.job_doc is not None and r.random() < 0.6:
            return mutate_json(self.job_doc, r)
        return r.choice([
            "",
            "x",
            "job-" + str(r.randrange(10**6)),
            "x" * r.choice([199, 200, 201, 5000, 70000]),
            "\x00\x01\x7f",
            "é✓🙂" * r.randrange(1, 40),
            "../../etc/passwd",
            "'; DROP TABLE jobs; --",
            "{\"name\": 1}",
            "null",
            json.dumps({"name": "fuzz", "mold": {"kind": "flat"}}),
        ])

    def number(self, f):
        r = self.rng
        t = f.type
        if t in (FD.TYPE_DOUBLE, FD.TYPE_FLOAT):
            v = r.choice([0.0, -0.0, 1.0, -1.0, 1e-300, 1e300, -1e300, math.inf, -math.inf,
                          math.nan, r.uniform(-10, 10), r.uniform(-1e6, 1e6)])
            if t == FD.TYPE_FLOAT and math.isfinite(v) and abs(v) > 3e38:
                v = math.copysign(math.inf, v)
            return v
        if t == FD.TYPE_BOOL:
            return r.random() < 0.5
        unsigned = t in (FD.TYPE_UINT32, FD.TYPE_UINT64, FD.TYPE_FIXED32, FD.TYPE_FIXED64)
        bits = 64 if t in (FD.TYPE_INT64, FD.TYPE_UINT64, FD.TYPE_SINT64, FD.TYPE_FIXED64,
                           FD.TYPE_SFIXED64) else 32
        if unsigned:
            return r.choice([0, 1, 2, 7, 1000, 2**bits - 1, 2**(bits - 1), r.randrange(2**bits)])
        return r.choice([0, 1, -1, 2, 7, 1000, 2**(bits - 1) - 1, -2**(bits - 1),
                         r.randrange(-2**(bits - 1), 2**(bits - 1))])

    def scalar(self, f):
        if f.type == FD.TYPE_STRING:
            return self.string(f.name)
        if f.type == FD.TYPE_BYTES:
            return bytes(self.rng.randrange(256) for _ in range(self.rng.choice([0, 3, 100])))
        if f.type == FD.TYPE_ENUM:
            values = [v.number for v in f.enum_type.values]
            return self.rng.choice(values + [len(values) + 5, -1, 2**31 - 1])
        return self.number(f)

    def fill(self, msg, depth=0):
        r = self.rng
        for f in msg.DESCRIPTOR.fields:
            if r.random() < 0.3:
                continue
            repeated = f.is_repeated if hasattr(f, "is_repeated") else f.label == FD.LABEL_REPEATED
            if f.type == FD.TYPE_MESSAGE:
                if f.message_type.GetOptions().map_entry:
                    continue
                if depth > 4:
                    continue
                if repeated:
                    n = r.choice([0, 1, 2, 3, 50]) if depth < 2 else r.choice([0, 1, 2])
                    for _ in range(n):
                        self.fill(getattr(msg, f.name).add(), depth + 1)
                else:
                    self.fill(getattr(msg, f.name), depth + 1)
                    getattr(msg, f.name).SetInParent()
            elif repeated:
                n = r.choice([0, 1, 3, 9, 12, 1000])
                getattr(msg, f.name).extend(self.scalar(f) for _ in range(n))
            else:
                try:
                    setattr(msg, f.name, self.scalar(f))
                except (ValueError, TypeError):
                    pass
        return msg


def valid_observation(cls, job_id, stage, command, rng):
    """The plan's own observation of a stage: its forces, commanded poses and predicted sheet."""
    o = cls(job_id=job_id, stage=stage)
    for g in command.stage.grasps:
        w = o.wrenches.add(robot=g.robot)
        w.force_n.CopyFrom(g.reaction_force_n)
        o.commanded_poses.append(g.tcp)
    v = command.predicted_sheet.vertices
    if v and rng.random() < 0.7:
        c = o.clouds.add(sensor_id="cam0",
                         xyz_f32=struct.pack(f"<{len(v)}f", *v))
        c.sensor_to_cell.position.SetInParent()
        c.sensor_to_cell.rotation.extend([1, 0, 0, 0, 1, 0, 0, 0, 1])
    return o


def leaves(msg, out):
    """Every (message, field, index) a value is set at, nested messages included."""
    for f, value in msg.ListFields():
        if f.type == FD.TYPE_MESSAGE:
            items = value if (f.is_repeated if hasattr(f, "is_repeated")
                              else f.label == FD.LABEL_REPEATED) else [value]
            for m in items:
                leaves(m, out)
            out.append((msg, f, None))
        elif hasattr(value, "__len__") and not isinstance(value, (str, bytes)):
            out.extend((msg, f, i) for i in range(min(len(value), 20)))
            out.append((msg, f, None))
        else:
            out.append((msg, f, None))


def mutate(o, gen, rng):
    """Changes one set field: off by a plausible error, a random value, cleared, or (repeated)
    cut or grown."""
    spots = []
    leaves(o, spots)
    if not spots:
        return
    msg, f, i = rng.choice(spots)
    if rng.random() < 0.2:
        msg.ClearField(f.name)
        return
    field = getattr(msg, f.name)
    if f.type == FD.TYPE_MESSAGE:
        if hasattr(field, "add") and rng.random() < 0.5:
            gen.fill(field.add(), 2)
        elif hasattr(field, "add") and len(field):
            del field[rng.randrange(len(field)):]
        return
    plausible = f.type in (FD.TYPE_DOUBLE, FD.TYPE_FLOAT) and rng.random() < 0.6
    try:
        if plausible and i is None and not hasattr(field, "append"):
            # A plausible error: the value off by up to ±40 % plus a little.
            setattr(msg, f.name, field * rng.uniform(0.6, 1.4) + rng.gauss(0, 0.01))
        elif plausible and i is not None:
            field[i] = field[i] * rng.uniform(0.6, 1.4) + rng.gauss(0, 0.01)
        elif i is None and hasattr(field, "append"):
            if rng.random() < 0.5 and len(field):
                del field[rng.randrange(len(field)):]
            else:
                field.extend(gen.scalar(f) for _ in range(rng.choice([1, 3])))
        elif i is None:
            setattr(msg, f.name, gen.scalar(f))
        elif f.type == FD.TYPE_BYTES:
            pass
        else:
            field[i] = gen.scalar(f)
    except (ValueError, TypeError, IndexError):
        pass


def main(binary, seed, cases):
    rng = random.Random(seed)
    server, addrs = layup_server.start(binary)
    try:
        http = "http://" + addrs["http"]
        channel, pool = layup_server.connect(addrs["grpc"])
        planner = pool.FindServiceByName("layup.v1.Planner")

        # A real job to aim at: the table job, planned.
        with open(os.path.join(ROOT, "examples", "table_job.json"), "rb") as f:
            body = f.read()
        r = urllib.request.Request(http + "/v1/jobs", data=body, method="POST",
                                   headers={"content-type": "application/json"})
        job_id = json.load(urllib.request.urlopen(r, timeout=30))["id"]
        for _ in range(600):
            with urllib.request.urlopen(f"{http}/v1/jobs/{job_id}", timeout=10) as resp:
                status = json.load(resp)["status"]
            if status in ("succeeded", "failed", "cancelled"):
                break
            time.sleep(0.5)
        assert status == "succeeded", f"the table job ended {status}"
        gen = Gen(rng, [job_id], json.loads(body))

        def check(method, request, code, detail):
            if code in BAD:
                items = request if isinstance(request, list) else [request]
                for k, item in enumerate(items):
                    with open(f"grpc_fuzz_failure_{k}.bin", "wb") as f:
                        f.write(item.SerializeToString())
                print(f"FAIL {method}: {code} {detail!r}\nrequest: {request}"[:4000])
                sys.exit(1)

        counts = {}
        # First (the random phase below may delete the job): Monitor streams of valid observations (the plan's own forces, poses and sheet) with a
        # few fields changed: these reach the judgement, the re-simulation and the correction.
        stages_m = planner.FindMethodByName("StreamStages")
        stages_call = channel.unary_stream(
            f"/{planner.full_name}/StreamStages",
            request_serializer=message_factory.GetMessageClass(
                stages_m.input_type).SerializeToString,
            response_deserializer=message_factory.GetMessageClass(stages_m.output_type).FromString)
        stages_req = message_factory.GetMessageClass(stages_m.input_type)
        commands = list(stages_call(stages_req(job_id=job_id, include_sheet=True), timeout=30))
        mon = planner.FindMethodByName("Monitor")
        obs_cls = message_factory.GetMessageClass(mon.input_type)
        dec_cls = message_factory.GetMessageClass(mon.output_type)
        monitor = channel.stream_stream(f"/{planner.full_name}/Monitor",
                                        request_serializer=obs_cls.SerializeToString,
                                        response_deserializer=dec_cls.FromString)
        for case in range(max(1, cases // 4)):
            requests = []
            for k in range(rng.choice([1, 2, 3])):
                stage = rng.randrange(len(commands))
                o = valid_observation(obs_cls, job_id, stage, commands[stage], rng)
                o.sequence = case * 10 + k
                if rng.random() < 0.3:
                    o.execution_id = f"fuzz-{seed}-{rng.randrange(4)}"
                for _ in range(rng.choice([0, 1, 1, 2, 3])):
                    mutate(o, gen, rng)
                requests.append(o)
            answers = []
            try:
                for d in monitor(iter(requests), timeout=300):
                    answers.append(d)
                code, detail = grpc.StatusCode.OK, ""
            except grpc.RpcError as e:
                code, detail = e.code(), e.details()
            check("Monitor (mutated)", requests, code, detail)
            if code == grpc.StatusCode.OK and len(answers) != len(requests):
                print(f"FAIL Monitor (mutated): {len(answers)} decisions for {len(requests)}")
                sys.exit(1)
            for d in answers:
                kind = dec_cls.DESCRIPTOR.fields_by_name["case"].enum_type
                counts["decision " + kind.values_by_number[d.case].name] = (
                    counts.get("decision " + kind.values_by_number[d.case].name, 0) + 1)
        for m in planner.methods:
            req_cls = message_factory.GetMessageClass(m.input_type)
            resp_cls = message_factory.GetMessageClass(m.output_type)
            path = f"/{planner.full_name}/{m.name}"
            kind = (m.client_streaming, m.server_streaming)
            for _ in range(cases):
                if kind == (False, False):
                    call = channel.unary_unary(path, request_serializer=req_cls.SerializeToString,
                                               response_deserializer=resp_cls.FromString)
                    request = gen.fill(req_cls())
                    try:
                        call(request, timeout=60)
                        code, detail = grpc.StatusCode.OK, ""
                    except grpc.RpcError as e:
                        code, detail = e.code(), e.details()
                    check(m.name, request, code, detail)
                elif kind == (False, True):
                    call = channel.unary_stream(path, request_serializer=req_cls.SerializeToString,
                                                response_deserializer=resp_cls.FromString)
                    request = gen.fill(req_cls())
                    try:
                        for _ in call(request, timeout=30):
                            pass
                        code, detail = grpc.StatusCode.OK, ""
                    except grpc.RpcError as e:
                        code, detail = e.code(), e.details()
                    check(m.name, request, code, detail)
                else:
                    call = channel.stream_stream(path,
                                                 request_serializer=req_cls.SerializeToString,
                                                 response_deserializer=resp_cls.FromString)
                    requests = [gen.fill(req_cls()) for _ in range(rng.choice([1, 2, 5]))]
                    answers = 0
                    try:
                        for _ in call(iter(requests), timeout=120):
                            answers += 1
                        code, detail = grpc.StatusCode.OK, ""
                    except grpc.RpcError as e:
                        code, detail = e.code(), e.details()
                    check(m.name, requests, code, detail)
                    if code == grpc.StatusCode.OK and answers != len(requests):
                        print(f"FAIL {m.name}: {answers} decisions for {len(requests)} "
                              f"observations\nrequests: {requests}"[:4000])
                        sys.exit(1)
                counts[code.name] = counts.get(code.name, 0) + 1
        with urllib.request.urlopen(http + "/healthz", timeout=10) as resp:
            assert resp.status == 200
        assert server.poll() is None, "the server exited"
        # Jobs the validation accepts are planned without an internal error (a planner panic
        # on an odd but valid job): the table job with one value changed, submitted until
        # eight are accepted (at most 200 tries), each given up to 30 s (one worker), the
        # accepted ones of the random phase too.
        accepted = []
        for _ in range(200):
            if len(accepted) >= 8:
                break
            base = json.loads(body)
            if rng.random() < 0.4:
                # Home angles, random: most put an arm into the table or the other arm (refused
                # naming the robot), the rest add the approach and the retreat to the search.
                for robot in base["robots"]:
                    robot["home_joints"] = [rng.uniform(-math.pi, math.pi) for _ in range(6)]
            doc = mutate_json(base, rng, changes=1)
            r = urllib.request.Request(http + "/v1/jobs", data=doc.encode(), method="POST",
                                       headers={"content-type": "application/json"})
            try:
                with urllib.request.urlopen(r, timeout=30) as resp:
                    accepted.append(json.load(resp)["id"])
            except urllib.error.HTTPError as e:
                if e.code >= 500:
                    print(f"FAIL POST /v1/jobs: {e.code} {e.read()[:500]!r}\njob: {doc[:2000]}")
                    sys.exit(1)
        counts["mutated jobs accepted"] = len(accepted)
        deadline = time.time() + 30 * max(1, len(accepted))
        for job in accepted:
            while time.time() < deadline:
                with urllib.request.urlopen(f"{http}/v1/jobs/{job}", timeout=10) as resp:
                    if json.load(resp)["status"] in ("succeeded", "failed", "cancelled"):
                        break
                time.sleep(0.5)
        submitted = 0
        for status in ("succeeded", "failed"):
            with urllib.request.urlopen(f"{http}/v1/jobs?status={status}&limit=500",
                                        timeout=10) as resp:
                for j in json.load(resp)["jobs"]:
                    submitted += 1
                    kind = (j.get("error") or {}).get("kind")
                    if kind == "internal":
                        print(f"FAIL SubmitJob: job {j['id']} failed internally: {j['error']}")
                        sys.exit(1)
        counts["jobs finished"] = submitted
        print(f"grpc_fuzz: seed {seed}, {cases} cases per method, statuses {counts}: ok")
    finally:
        server.terminate()
        server.wait(timeout=30)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1,
         int(sys.argv[3]) if len(sys.argv) > 3 else 40)
