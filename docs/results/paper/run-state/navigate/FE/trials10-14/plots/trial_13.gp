set terminal pngcairo size 1400,900 font 'Sans,12'
set output '/work/runs/paper/navigate/FE/trials10-14/trial_13.png'
set title "FE — forest scene1 — trial 13 (seed 113): 3/3 waypoints, 1 collision(s), 38.0 s, peak |vy| 1.12 m/s" noenhanced
set size ratio -1
set xrange [-4:52]
set yrange [-17:17]
set xlabel 'x (m)'
set ylabel 'y (m)'
set key outside right top
set grid lc rgb '#dddddd'
plot '/work/runs/paper/navigate/FE/trials10-14/plots/trial_13.dat' index 2 using 1:2 with lines lw 0.6 lc rgb '#b0b8c8' title 'sampled rollouts', \
     '/work/runs/paper/navigate/FE/trials10-14/plots/trial_13.dat' index 3 using 1:2 with lines lw 1.5 lc rgb '#ff9900' title 'lowest-cost rollout', \
     '/work/runs/paper/navigate/FE/trials10-14/plots/trial_13.dat' index 0 using 1:2:3 with circles fs solid 1.0 lc rgb '#2e7d32' title 'trees', \
     '/work/runs/paper/navigate/FE/trials10-14/plots/trial_13.dat' index 1 using 1:2:3 with circles lw 2 lc rgb '#7b1fa2' title 'waypoints', \
     '/work/runs/paper/navigate/FE/trials10-14/plots/trial_13.dat' index 1 using 1:2:4 with labels offset 0,1.8 tc rgb '#7b1fa2' notitle, \
     '/work/runs/paper/navigate/FE/trials10-14/plots/trial_13.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#1565c0' title 'path', \
     '/work/runs/paper/navigate/FE/trials10-14/plots/trial_13.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#d50000' title 'collisions'
