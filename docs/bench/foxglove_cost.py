"""What `decswarm run --foxglove` costs in ticks/s: formation-circle.toml in lockstep for
2000 ticks, without the flag, with it and no client, and with a client (Python's
`websockets`, `pip install websockets`) subscribed to every channel; five runs of each,
interleaved. Run from anywhere after `cargo build --release`; prints each run and the
medians."""
import tempfile
import asyncio, json, subprocess, sys, statistics, struct
import os
ROOT=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN=os.path.join(ROOT,'target/release/decswarm')
SC=os.path.join(ROOT,'launch/formation-circle.toml')
OUT=tempfile.mkdtemp(prefix='foxglove-cost-')
SETS=['--set','max_ticks=2000','--set','formation.arrive_tolerance=0.001']
async def client(url, counts):
    import websockets
    async with websockets.connect(url, subprotocols=['foxglove.sdk.v1'], max_size=None) as ws:
        sid=0
        async for m in ws:
            if isinstance(m, str):
                v=json.loads(m)
                if v.get('op')=='advertise':
                    subs=[]
                    for ch in v['channels']:
                        sid+=1; subs.append({'id':sid,'channelId':ch['id']})
                    await ws.send(json.dumps({'op':'subscribe','subscriptions':subs}))
            else:
                counts[0]+=1; counts[1]+=len(m)
async def one(mode, i):
    out=f'{OUT}/{mode}-{i}'
    args=[BIN,'run',SC,'--out',out]+SETS
    if mode!='plain': args+=['--foxglove','127.0.0.1:0']
    p=await asyncio.create_subprocess_exec(*args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    await p.stdout.readline()
    counts=[0,0]; task=None
    if mode!='plain':
        url=(await p.stdout.readline()).decode().split()[1]
        if mode=='client': task=asyncio.create_task(client(url, counts))
    await p.stdout.read()
    await p.wait()
    if task:
        await asyncio.sleep(0.2); task.cancel()
    s=json.load(open(out+'/summary.json'))
    return s['ticks_per_s'], s['ticks'], counts
async def main():
    res={'plain':[], 'flag':[], 'client':[]}
    for i in range(5):
        for mode in res:
            tps,ticks,c=await one(mode,i)
            res[mode].append(tps)
            print(mode, i, round(tps,1), ticks, c, flush=True)
    for m,v in res.items(): print(m, 'median ticks/s %.1f'%statistics.median(v), [round(x) for x in v])
asyncio.run(main())
