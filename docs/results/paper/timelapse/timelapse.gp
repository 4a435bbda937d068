# terrafe rollout timelapse: gnuplot timelapse.gp
set terminal pngcairo size 1120,600 font 'DejaVu Sans,11'
set output '/work/runs/paper/timelapse/timelapse.png'
set multiplot layout 1,2 title "scene1 (extrapolation): fastest turn, t = 12.8-20.8 s, mean speed 2.74 m/s, mean |yaw rate| 0.60 rad/s\n3.0 s open-loop rollouts on the logged commands every 1.0 s (FE coefficients from the 100 preceding transitions)" noenhanced
set size ratio -1
set grid
set key top left box opaque font ',9'
set xlabel 'x (m, world)'
set ylabel 'y (m, world)'
set xrange [26.190:65.474]
set yrange [-16.788:22.496]
set title "FE (1 model)\nposition error after 3.0 s: mean 0.94 m, max 1.73 m" noenhanced
plot '/work/runs/paper/timelapse/timelapse.dat' index 2 using 1:2 with lines lw 1.6 lc rgb '#1565c0' title 'FE predicted' noenhanced, \
     '/work/runs/paper/timelapse/timelapse.dat' index 2 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 3 using 1:2 with lines lw 1.6 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 3 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 4 using 1:2 with lines lw 1.6 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 4 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 5 using 1:2 with lines lw 1.6 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 5 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 6 using 1:2 with lines lw 1.6 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 6 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 7 using 1:2 with lines lw 1.6 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 7 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 0 using 1:2 with lines lw 2 lc rgb 'black' title 'logged path', \
     '/work/runs/paper/timelapse/timelapse.dat' index 1 using 1:2 with points pt 7 ps 1.1 lc rgb 'black' title 'rollout starts', \
     '/work/runs/paper/timelapse/timelapse.dat' index 1 using 4:5:(sprintf('+%.0f s', $3 - 12.800)) with labels center font ',9' tc rgb '#444444' notitle
set title "NODE (1 model)\nposition error after 3.0 s: mean 2.40 m, max 6.33 m" noenhanced
plot '/work/runs/paper/timelapse/timelapse.dat' index 8 using 1:2 with lines lw 1.6 lc rgb '#c62828' title 'NODE predicted' noenhanced, \
     '/work/runs/paper/timelapse/timelapse.dat' index 8 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 9 using 1:2 with lines lw 1.6 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 9 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 10 using 1:2 with lines lw 1.6 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 10 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 11 using 1:2 with lines lw 1.6 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 11 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 12 using 1:2 with lines lw 1.6 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 12 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 13 using 1:2 with lines lw 1.6 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 13 every ::30::30 using 1:2 with points pt 6 ps 0.9 lc rgb '#c62828' notitle, \
     '/work/runs/paper/timelapse/timelapse.dat' index 0 using 1:2 with lines lw 2 lc rgb 'black' title 'logged path', \
     '/work/runs/paper/timelapse/timelapse.dat' index 1 using 1:2 with points pt 7 ps 1.1 lc rgb 'black' title 'rollout starts', \
     '/work/runs/paper/timelapse/timelapse.dat' index 1 using 6:7:(sprintf('+%.0f s', $3 - 12.800)) with labels center font ',9' tc rgb '#444444' notitle
unset multiplot
