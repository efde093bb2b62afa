"""A Python robot-cell client that knows nothing of the .proto (reflection only): SubmitJob
(idempotent; a bad job is INVALID_ARGUMENT), WatchJob, StreamStages with the predicted sheet, then
one Monitor stream: the plan's own sheet (its vertices as the cloud) and forces must continue
(also with the robots' joint angles reported),
forces 1.5x the simulated ones must halt (beyond the material-error halt limit), and malformed
observations (a NaN joint angle among them) are answered REJECTED naming the field while the
stream goes on. Observations naming an execution share a stored session: stage 1 corrected in
one execution is judged against the corrected reference on a later stream naming it, against the
plan's on a stream naming another. A message that does
not decode ends a Monitor stream with gRPC's status for it (INTERNAL), not with OK.

    python tests/python/grpc_cell_client.py PATH/TO/layup      (needs grpcio, grpcio-reflection)

Run by .ci/run in a virtualenv; exits non-zero on any mismatch.
"""

import os
import struct
import sys

import grpc
from google.protobuf import message_factory

import layup_server

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONTINUE, CORRECT, HALT, REJECTED = 1, 2, 3, 4  # layup.v1.DecisionCase
SUCCEEDED = 3  # layup.v1.JobStatus


def main(binary):
    with open(os.path.join(ROOT, "examples", "table_job.json")) as f:
        job_json = f.read()
    server, addrs = layup_server.start(binary)
    try:
        channel, pool = layup_server.connect(addrs["grpc"])
        planner = pool.FindServiceByName("layup.v1.Planner")

        def message(name):
            return message_factory.GetMessageClass(pool.FindMessageTypeByName("layup.v1." + name))

        def stub(name, kind="unary"):
            m = planner.FindMethodByName(name)
            req = message_factory.GetMessageClass(m.input_type)
            resp = message_factory.GetMessageClass(m.output_type)
            make = {"unary": channel.unary_unary, "server": channel.unary_stream,
                    "bidi": channel.stream_stream}[kind]
            call = make(f"/layup.v1.Planner/{name}", request_serializer=req.SerializeToString,
                        response_deserializer=resp.FromString)
            return req, call

        Submit, submit = stub("SubmitJob")
        job = submit(Submit(job_json=job_json, idempotency_key="cell-1"), timeout=30)
        again = submit(Submit(job_json=job_json, idempotency_key="cell-1"), timeout=30)
        assert job.id == again.id, "the idempotency key gave another job"
        try:
            submit(Submit(job_json='{"ply": 3}'), timeout=10)
            raise AssertionError("a bad job was accepted")
        except grpc.RpcError as e:
            assert e.code() == grpc.StatusCode.INVALID_ARGUMENT, e.code()

        Watch, watch = stub("WatchJob", "server")
        for event in watch(Watch(job_id=job.id), timeout=120):
            if event.terminal:
                break
        assert event.terminal and event.job.status == SUCCEEDED, event

        Stages, stages = stub("StreamStages", "server")
        commands = list(stages(Stages(job_id=job.id, include_sheet=True), timeout=30))
        assert len(commands) == 3, len(commands)
        assert all(len(c.predicted_sheet.vertices) > 0 for c in commands)

        Observation, monitor = stub("Monitor", "bidi")
        Vec3, Pose = message("Vec3"), message("Pose")

        def observation(stage, sequence, force_scale=1.0, cloud=True):
            command = commands[min(stage, len(commands) - 1)]
            o = Observation(job_id=job.id, stage=stage, sequence=sequence)
            for g in command.stage.grasps:
                f = g.reaction_force_n
                o.wrenches.add(robot=g.robot, force_n=Vec3(
                    x=f.x * force_scale, y=f.y * force_scale, z=f.z * force_scale))
                o.commanded_poses.append(g.tcp)
            if cloud:
                v = command.predicted_sheet.vertices
                xyz = b"".join(struct.pack("<3f", v[3 * i], v[3 * i + 1], v[3 * i + 2])
                               for i in range(len(v) // 3))
                identity = Pose(position=Vec3(), rotation=[1, 0, 0, 0, 1, 0, 0, 0, 1])
                o.clouds.add(sensor_id="cam0", xyz_f32=xyz, sensor_to_cell=identity)
            return o

        ragged = observation(0, 5)
        ragged.clouds[0].xyz_f32 = b"\x00" * 13
        nan_force = observation(0, 6, cloud=False)
        nan_force.wrenches[0].force_n.x = float("nan")
        other_job = observation(0, 7, cloud=False)
        other_job.job_id = "no-such-job"
        nan_joint = observation(0, 9, cloud=False)
        for g in commands[0].stage.grasps:
            nan_joint.joint_angles.add(rad=list(g.joints_rad))
        nan_joint.joint_angles[0].rad[2] = float("nan")
        # A cell that reports its joint angles (here the plan's own): the same decision.
        with_joints = observation(1, 2)
        for g in commands[1].stage.grasps:
            with_joints.joint_angles.add(rad=list(g.joints_rad))
        sent = [observation(0, 1), with_joints, observation(0, 3, force_scale=1.5),
                observation(99, 4, cloud=False), ragged, nan_force, other_job, observation(2, 8),
                nan_joint]
        got = list(monitor(iter(sent), timeout=120))
        report = [(d.sequence, d.case, d.rejected_field, d.reason[:120]) for d in got]
        assert [d.sequence for d in got] == [o.sequence for o in sent], report
        # The plan's own sheet and forces: every error within tolerance.
        assert [got[i].case for i in (0, 1, 7)] == [CONTINUE] * 3, report
        # The cloud summary through reflection: the sheet's vertices kept, no robot in view.
        assert got[0].cloud.points_kept > 0 and got[0].cloud.on_robots == 0, got[0].cloud
        # 1.5x the simulated forces: a material error beyond the halt limit.
        assert got[2].case == HALT and "material_error" in got[2].reason, report
        rejected = [(got[i].case, got[i].rejected_field) for i in (3, 4, 5, 6, 8)]
        assert rejected == [(REJECTED, "stage"), (REJECTED, "clouds[0].xyz_f32"),
                            (REJECTED, "wrenches[0].force_n"), (REJECTED, "job_id"),
                            (REJECTED, "joint_angles[0].rad[2]")], report

        # Executions: 3 cm more droop than planned at stage 1 is corrected in `py-ply-1`; a new
        # stream naming `py-ply-1` resumes its session (the reference is the corrected state's),
        # one naming `py-ply-2` starts from the plan.
        droop = next(c.value for c in commands[1].stage.constraints if c.name == "droop")

        def droop_reading(sequence, execution):
            o = Observation(job_id=job.id, stage=1, sequence=sequence, execution_id=execution)
            o.measured.add(name="droop", value=droop + 0.03)
            return o

        def one(o):
            (d,) = list(monitor(iter([o]), timeout=120))
            assert d.execution_id == o.execution_id, d
            return d, next(e.archived for e in d.errors if e.name == "droop")

        first, _ = one(droop_reading(20, "py-ply-1"))
        assert first.case == CORRECT, first.reason
        resumed, resumed_ref = one(droop_reading(21, "py-ply-1"))
        assert resumed.case != REJECTED and abs(resumed_ref - droop) > 1e-6, (resumed_ref, droop)
        other, other_ref = one(droop_reading(22, "py-ply-2"))
        assert other.case == CORRECT and other_ref == droop, (other.reason, other_ref, droop)

        raw = channel.stream_stream("/layup.v1.Planner/Monitor",
                                    request_serializer=lambda b: b,
                                    response_deserializer=lambda b: b)
        try:
            list(raw(iter([b"\xff\xff\xff"]), timeout=30))
            raise AssertionError("an undecodable observation ended the stream with OK")
        except grpc.RpcError as e:
            assert e.code() == grpc.StatusCode.INTERNAL and "decode" in e.details(), e
        print("python gRPC cell client: SubmitJob, StreamStages, Monitor "
              "(continue, halt, rejected, executions resumed): ok")
    finally:
        server.kill()
        server.wait()


if __name__ == "__main__":
    main(sys.argv[1])
