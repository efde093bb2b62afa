"""A Python robot-cell client that knows nothing of the .proto (reflection only): SubmitJob
(idempotent; a bad job is INVALID_ARGUMENT), WatchJob, StreamStages with the predicted sheet, then
one Monitor stream: the plan's own sheet (its vertices as the cloud) and forces must continue,
forces 1.5x the simulated ones must halt (beyond the material-error halt limit), and malformed
observations are answered REJECTED naming the field while the stream goes on.

    python tests/python/grpc_cell_client.py PATH/TO/layup      (needs grpcio, grpcio-reflection)

Run by .ci/run in a virtualenv; exits non-zero on any mismatch.
"""
import json, os, subprocess, sys, tempfile, struct
import grpc
from google.protobuf import descriptor_pool, message_factory
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import ProtoReflectionDescriptorDatabase
ROOT=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN=sys.argv[1]
JOB=open(os.path.join(ROOT,'examples','table_job.json')).read()
tmp=tempfile.mkdtemp()
server=subprocess.Popen([BIN,'serve','--http','127.0.0.1:0','--grpc','127.0.0.1:0','--db',f'sqlite://{tmp}/py.db','--workers','1'],stdout=subprocess.PIPE,env={**os.environ,'LAYUP_LOG':'warn'})
try:
    addrs=json.loads(server.stdout.readline()); ch=grpc.insecure_channel(addrs['grpc'])
    grpc.channel_ready_future(ch).result(timeout=10)
    pool=descriptor_pool.DescriptorPool(ProtoReflectionDescriptorDatabase(ch))
    P=pool.FindServiceByName('layup.v1.Planner')
    def stub(name, kind='uu'):
        m=P.FindMethodByName(name); req=message_factory.GetMessageClass(m.input_type); resp=message_factory.GetMessageClass(m.output_type)
        make={'uu':ch.unary_unary,'us':ch.unary_stream,'ss':ch.stream_stream}[kind]
        return req, make(f'/layup.v1.Planner/{name}', request_serializer=req.SerializeToString, response_deserializer=resp.FromString)
    Sub,submit=stub('SubmitJob')
    job=submit(Sub(job_json=JOB, idempotency_key='py-1'), timeout=30)
    job2=submit(Sub(job_json=JOB, idempotency_key='py-1'), timeout=30)
    assert job.id==job2.id, 'idempotency'
    try:
        submit(Sub(job_json='{"ply": 3}'), timeout=10); raise AssertionError('bad job accepted')
    except grpc.RpcError as e:
        assert e.code()==grpc.StatusCode.INVALID_ARGUMENT, e.code()
    W,watch=stub('WatchJob','us')
    for ev in watch(W(job_id=job.id), timeout=120):
        if ev.terminal: break
    assert ev.job.status==3, ev
    S,stream=stub('StreamStages','us')
    cmds=list(stream(S(job_id=job.id, include_sheet=True), timeout=30))
    assert len(cmds)==3 and all(len(c.predicted_sheet.vertices)>0 for c in cmds)
    O,monitor=stub('Monitor','ss')
    Obs=O
    M=lambda n: message_factory.GetMessageClass(pool.FindMessageTypeByName('layup.v1.'+n))
    Vec3,Wrench,Cloud,Pose=M('Vec3'),M('GripperWrench'),M('PointCloud'),M('Pose')
    def obs(stage, seq, force_scale=1.0, cloud=True, **kw):
        c=cmds[min(stage,len(cmds)-1)]; o=Obs(job_id=job.id, stage=stage, sequence=seq)
        for g in c.stage.grasps:
            f=g.reaction_force_n; o.wrenches.add(robot=g.robot, force_n=Vec3(x=f.x*force_scale,y=f.y*force_scale,z=f.z*force_scale))
            o.commanded_poses.append(g.tcp)
        if cloud:
            v=c.predicted_sheet.vertices
            xyz=b''.join(struct.pack('<3f',v[3*i],v[3*i+1],v[3*i+2]) for i in range(len(v)//3))
            ident=Pose(position=Vec3(x=0,y=0,z=0), rotation=[1,0,0,0,1,0,0,0,1])
            o.clouds.add(sensor_id='cam0', xyz_f32=xyz, sensor_to_cell=ident)
        for k,v in kw.items(): setattr(o,k,v)
        return o
    msgs=[obs(0,1), obs(1,2), obs(0,3,force_scale=1.5), obs(99,4,cloud=False)]
    bad=obs(0,5); bad.clouds[0].xyz_f32=b'\x00'*13; msgs.append(bad)
    nan=obs(0,6,cloud=False); nan.wrenches[0].force_n.x=float('nan'); msgs.append(nan)
    other=obs(0,7,cloud=False); other.job_id='no-such-job'; msgs.append(other)
    msgs.append(obs(2,8))
    out=list(monitor(iter(msgs), timeout=60))
    names={1:'CONTINUE',2:'CORRECT',3:'HALT',4:'REJECTED'}
    report=[(d.sequence, names.get(d.case, d.case), d.rejected_field, d.reason[:120]) for d in out]
    assert len(out)==len(msgs), report
    assert [d.sequence for d in out]==[m.sequence for m in msgs], report
    assert out[0].case==1 and out[1].case==1 and out[7].case==1, report
    assert out[2].case==3 and 'material_error' in out[2].reason, report
    assert out[3].case==4 and out[3].rejected_field=='stage'
    assert out[4].case==4 and out[4].rejected_field.startswith('clouds[0]')
    assert out[5].case==4 and 'wrenches' in out[5].rejected_field
    assert out[6].case==4 and out[6].rejected_field=='job_id'
    # A message that does not decode ends the stream with gRPC's status for a request that does
    # not parse (INTERNAL, as the unary calls answer), not with a silent OK.
    raw=ch.stream_stream('/layup.v1.Planner/Monitor', request_serializer=lambda b: b, response_deserializer=lambda b: b)
    try:
        list(raw(iter([b'\xff\xff\xff']), timeout=30)); raise AssertionError('garbage observation ended OK')
    except grpc.RpcError as e:
        assert e.code()==grpc.StatusCode.INTERNAL and 'decode' in e.details(), (e.code(), e.details())
    print('python gRPC cell client: SubmitJob, StreamStages, Monitor (continue, halt, rejected): ok')
finally:
    server.kill(); server.wait()
