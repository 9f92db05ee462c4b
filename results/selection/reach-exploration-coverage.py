# Reaching (sim/reaching.cc re-written in plain Python: theta_dd = a, exact constant-acceleration
# steps of 0.1 s, start (pi/2, 0) at rest, reset probability 0.04 per step): of the exploratory
# roll-outs with N(0, std^2) draws (clipped to +-50) held for K steps, the share whose
# end-effector comes within 0.1 / 0.2 of x_des = (0.5, 0), the median closest approach, and the
# mean |theta_dot_1| + |theta_dot_2|. Output: reach-exploration-coverage.txt. 2026-12-21.
import math, random
random.seed(0)
dt=0.1
def ee(t1,t2):
    return (math.cos(t1)+math.cos(t1+t2), math.sin(t1)+math.sin(t1+t2))
def clip(x): return max(-50,min(50,x))
def run(K,std,N=3000):
    c1=c2=0; mins=[]; speeds=[]
    for _ in range(N):
        t1,t2,v1,v2=math.pi/2,0.0,0.0,0.0; t=0; dmin=9; a1=a2=0
        while True:
            if t%K==0: a1=clip(random.gauss(0,std)); a2=clip(random.gauss(0,std))
            x,y=ee(t1,t2); d=math.hypot(x-0.5,y); dmin=min(dmin,d)
            t1+=v1*dt+0.5*dt*dt*a1; t2+=v2*dt+0.5*dt*dt*a2; v1+=dt*a1; v2+=dt*a2; t+=1
            speeds.append(abs(v1)+abs(v2))
            if random.random()<0.04: break
        mins.append(dmin); c1+=dmin<0.1; c2+=dmin<0.2
    mins.sort()
    return c1/N, c2/N, mins[N//2], sum(speeds)/len(speeds)
print("std K within0.1 within0.2 median_closest mean_speed (3000 roll-outs each)")
for std in (25,9):
  for K in (1,2,3,4,6,8):
    print(std,K,["%.3f"%x for x in run(K,std)])
