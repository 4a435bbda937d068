# terrafe k-step error: gnuplot kstep.gp
set terminal pngcairo size 1040,480 font 'DejaVu Sans,11'
set output '/work/runs/kstep-rollout-preceding/kstep.png'
set multiplot layout 1,2 title 'Accumulated k-step MSE of open-loop rollouts over logged commands: median, band = 10-90 %'
set logscale y
set format y '10^{%T}'
set grid
set key top left font ',10'
set xlabel 'prediction horizon (s)'
set ylabel 'accumulated MSE (raw units)'
set xrange [0:10.0000]
set yrange [3.54e-06:4.77e+04]
set title 'scene5 (interpolation)' noenhanced
plot '/work/runs/kstep-rollout-preceding/kstep.dat' index 0 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#1565c0' notitle, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 0 using 1:2 with lines lw 2 lc rgb '#1565c0' title 'FE (3 models, 3000 rollouts)' noenhanced, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 2 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#c62828' notitle, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 2 using 1:2 with lines lw 2 lc rgb '#c62828' title 'FE+rollout (3 models, 3000 rollouts)' noenhanced, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 4 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#2e7d32' notitle, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 4 using 1:2 with lines lw 2 lc rgb '#2e7d32' title 'FE+map (3 models, 3000 rollouts)' noenhanced, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 6 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#6a1b9a' notitle, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 6 using 1:2 with lines lw 2 lc rgb '#6a1b9a' title 'NODE (3 models, 3000 rollouts)' noenhanced
set yrange [1.56e-05:2.12e+06]
set title 'scene1 (extrapolation)' noenhanced
plot '/work/runs/kstep-rollout-preceding/kstep.dat' index 1 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#1565c0' notitle, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 1 using 1:2 with lines lw 2 lc rgb '#1565c0' title 'FE (3 models, 3000 rollouts, 133 diverged)' noenhanced, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 3 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#c62828' notitle, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 3 using 1:2 with lines lw 2 lc rgb '#c62828' title 'FE+rollout (3 models, 3000 rollouts, 169 diverged)' noenhanced, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 5 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#2e7d32' notitle, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 5 using 1:2 with lines lw 2 lc rgb '#2e7d32' title 'FE+map (3 models, 3000 rollouts, 129 diverged)' noenhanced, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 7 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#6a1b9a' notitle, \
     '/work/runs/kstep-rollout-preceding/kstep.dat' index 7 using 1:2 with lines lw 2 lc rgb '#6a1b9a' title 'NODE (3 models, 3000 rollouts)' noenhanced
unset multiplot
