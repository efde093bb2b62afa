"""A Python gRPC client that knows nothing of the .proto: it discovers layup.v1.Planner by
reflection, checks health, submits the example table job over REST, watches it over gRPC until it
ends, compares GetPlan with the REST plan, and deletes the job.

    python tests/python/grpc_client.py PATH/TO/layup      (needs grpcio, grpcio-reflection)

Run by .ci/run in a virtualenv; exits non-zero on any mismatch.
"""

import json
import math
import os
import sys
import urllib.error
import urllib.request

import grpc
from google.protobuf import message_factory

import layup_server

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(binary):
    server, addrs = layup_server.start(binary)
    try:
        http = "http://" + addrs["http"]
        channel, pool = layup_server.connect(addrs["grpc"])
        planner = pool.FindServiceByName("layup.v1.Planner")
        health = pool.FindServiceByName("grpc.health.v1.Health")

        def stub(service, name, streaming=False):
            m = service.FindMethodByName(name)
            req = message_factory.GetMessageClass(m.input_type)
            resp = message_factory.GetMessageClass(m.output_type)
            path = f"/{service.full_name}/{name}"
            make = channel.unary_stream if streaming else channel.unary_unary
            call = make(path, request_serializer=req.SerializeToString,
                        response_deserializer=resp.FromString)
            return req, call

        req, check = stub(health, "Check")
        status = check(req(service="layup.v1.Planner"), timeout=10)
        assert status.status == 1, f"health: {status}"  # SERVING

        with open(os.path.join(ROOT, "examples", "table_job.json"), "rb") as f:
            body = f.read()
        r = urllib.request.Request(http + "/v1/jobs", data=body, method="POST",
                                   headers={"content-type": "application/json"})
        job = json.load(urllib.request.urlopen(r, timeout=30))
        job_id = job["id"]

        req, watch = stub(planner, "WatchJob", streaming=True)
        last = None
        for event in watch(req(job_id=job_id), timeout=120):
            last = event
            if event.terminal:
                break
        assert last is not None and last.terminal, "WatchJob ended without a terminal event"
        assert last.job.status == 3, f"job did not succeed: {last}"  # JOB_STATUS_SUCCEEDED

        req, get_plan = stub(planner, "GetPlan")
        plan = get_plan(req(job_id=job_id), timeout=30)
        rest = json.load(urllib.request.urlopen(f"{http}/v1/jobs/{job_id}/plan", timeout=30))
        assert len(plan.stages) == len(rest["stages"]) == 3, "stage count"
        assert plan.total_time_s == rest["total_time_s"], "total_time_s"
        assert plan.counts.moves_checked == rest["counts"]["moves_checked"] >= 2, "moves_checked"
        assert not plan.stages[0].grasps[0].move_kind and plan.stages[1].grasps[0].move_kind
        assert list(plan.off_branch_stages) == rest["off_branch_stages"] == [], "off_branch_stages"
        for g, r in zip(plan.stages, rest["stages"]):
            assert g.transition_time_s == r["transition_time_s"]
            # The material-branch check (on by default): the table job's stages all hold.
            assert g.HasField("material_branch"), "material_branch missing"
            mb, rmb = g.material_branch, r["material_branch"]
            assert mb.holds and rmb["holds"], rmb
            assert mb.material_rel == rmb["material_rel"] == 0.15, "material_rel"
            assert mb.softer_force_change_n == rmb["softer_force_change_n"] > 0
            assert mb.force_limit_n == rmb["force_limit_n"] and mb.detail == rmb["detail"]
            for gg, rg in zip(g.grasps, r["grasps"]):
                assert list(gg.joints_rad) == rg["joints"], "joints"
                # The arms' clearances (proto3 optional doubles: present when the plan has them).
                assert gg.HasField("arm_clearance_m"), "arm_clearance_m missing"
                assert gg.arm_clearance_m == rg["arm_clearance_m"], "arm_clearance_m"
                assert gg.arm_clearance_to == rg["arm_clearance_to"], "arm_clearance_to"
                assert gg.wrist_clearance_m == rg["wrist_clearance_m"], "wrist_clearance_m"
                # How the robot got here (none at stage 0): the move and its clearances.
                assert gg.move_kind == rg.get("move_kind", ""), "move_kind"
                assert gg.HasField("move_arm_clearance_m") == ("move_arm_clearance_m" in rg)
                if "move_arm_clearance_m" in rg:
                    assert gg.move_kind in ("carried", "regrasp"), gg.move_kind
                    assert gg.move_arm_clearance_m == rg["move_arm_clearance_m"]
                    assert gg.move_arm_clearance_to == rg["move_arm_clearance_to"]
                    assert gg.move_wrist_clearance_m == rg["move_wrist_clearance_m"]
                assert [gg.tcp.position.x, gg.tcp.position.y, gg.tcp.position.z] == rg["position"]

        # With home angles (the arms upright): stage 0 is reached by the approach ("home") and
        # the plan ends with each robot's retreat, the same over gRPC as over REST.
        doc = json.loads(body)
        for robot in doc["robots"]:
            robot["home_joints"] = [0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0]
        r = urllib.request.Request(http + "/v1/jobs", data=json.dumps(doc).encode(),
                                   method="POST", headers={"content-type": "application/json"})
        home_id = json.load(urllib.request.urlopen(r, timeout=30))["id"]
        req, watch = stub(planner, "WatchJob", streaming=True)
        for event in watch(req(job_id=home_id), timeout=120):
            if event.terminal:
                assert event.job.status == 3, f"home job did not succeed: {event}"
                break
        req, get_plan = stub(planner, "GetPlan")
        hp = get_plan(req(job_id=home_id), timeout=30)
        hrest = json.load(urllib.request.urlopen(f"{http}/v1/jobs/{home_id}/plan", timeout=30))
        assert all(g.move_kind == "home" for g in hp.stages[0].grasps), hp.stages[0]
        assert len(hp.retreat) == len(hrest["retreat"]) == 2, "retreat"
        for g, r in zip(hp.retreat, hrest["retreat"]):
            assert g.robot == r["robot"] and list(g.joints_rad) == r["joints"], "retreat joints"
            assert g.HasField("arm_clearance_m") and g.arm_clearance_m == r["arm_clearance_m"]
            assert g.arm_clearance_m >= 0.01, g
            assert g.time_s == r["time_s"] and g.time_s > 0, "retreat time"
        for k in ("approach_time_s", "retreat_time_s", "cycle_time_s"):
            assert hp.HasField(k) and getattr(hp, k) == hrest[k], k
        assert abs(hp.cycle_time_s - hp.approach_time_s - hp.total_time_s - hp.retreat_time_s) < 1e-12

        req, get_job = stub(planner, "GetJob")
        try:
            get_job(req(job_id="no-such-job"), timeout=10)
            raise AssertionError("GetJob of an unknown id succeeded")
        except grpc.RpcError as e:
            assert e.code() == grpc.StatusCode.NOT_FOUND, e.code()

        # DeleteJob: the finished job goes for both front ends; a second delete is NOT_FOUND.
        req, delete_job = stub(planner, "DeleteJob")
        gone = delete_job(req(job_id=job_id), timeout=30)
        assert gone.job_id == job_id and gone.decisions == 0 and gone.executions == 0, gone
        try:
            urllib.request.urlopen(f"{http}/v1/jobs/{job_id}", timeout=30)
            raise AssertionError("the job deleted over gRPC is still served over REST")
        except urllib.error.HTTPError as e:
            assert e.code == 404, e.code
        try:
            delete_job(req(job_id=job_id), timeout=10)
            raise AssertionError("DeleteJob of a deleted job succeeded")
        except grpc.RpcError as e:
            assert e.code() == grpc.StatusCode.NOT_FOUND, e.code()
        print(f"python gRPC client: reflection, health, WatchJob, GetPlan = REST ({len(plan.stages)} stages), DeleteJob: ok")
    finally:
        server.kill()
        server.wait()


if __name__ == "__main__":
    main(sys.argv[1])
