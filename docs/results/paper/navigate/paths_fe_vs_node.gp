set terminal pngcairo size 1600,1000 font 'Sans,11'
set output '/work/runs/paper/navigate/paths_fe_vs_node.png'
set multiplot layout 2,2 title 'Closed loop on ice (scene1) in seeded forests: the same forests for every model' font 'Sans,14'
set size ratio -1
set xrange [-4:52]
set yrange [-14:14]
set xlabel 'x [m]'
set ylabel 'y [m]'
set key top left opaque box font 'Sans,9'
set grid lc rgb '#dddddd'
set title 'trial 0' noenhanced
plot '/work/runs/paper/navigate/FE/trials00-04/plots/trial_00.dat' index 0 using 1:2:3 with circles fs solid 1.0 lc rgb '#81c784' notitle, \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_00.dat' index 1 using 1:2:3 with circles lw 2 lc rgb '#7b1fa2' title 'waypoints', \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_00.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#1565c0' title 'FE' noenhanced, \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_00.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#1565c0' title 'FE collisions' noenhanced, \
     '/work/runs/paper/navigate/NODE/trials00-04/plots/trial_00.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#d84315' title 'NODE' noenhanced, \
     '/work/runs/paper/navigate/NODE/trials00-04/plots/trial_00.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#d84315' title 'NODE collisions' noenhanced
set title 'trial 1' noenhanced
plot '/work/runs/paper/navigate/FE/trials00-04/plots/trial_01.dat' index 0 using 1:2:3 with circles fs solid 1.0 lc rgb '#81c784' notitle, \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_01.dat' index 1 using 1:2:3 with circles lw 2 lc rgb '#7b1fa2' title 'waypoints', \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_01.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#1565c0' title 'FE' noenhanced, \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_01.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#1565c0' title 'FE collisions' noenhanced, \
     '/work/runs/paper/navigate/NODE/trials00-04/plots/trial_01.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#d84315' title 'NODE' noenhanced, \
     '/work/runs/paper/navigate/NODE/trials00-04/plots/trial_01.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#d84315' title 'NODE collisions' noenhanced
set title 'trial 2' noenhanced
plot '/work/runs/paper/navigate/FE/trials00-04/plots/trial_02.dat' index 0 using 1:2:3 with circles fs solid 1.0 lc rgb '#81c784' notitle, \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_02.dat' index 1 using 1:2:3 with circles lw 2 lc rgb '#7b1fa2' title 'waypoints', \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_02.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#1565c0' title 'FE' noenhanced, \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_02.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#1565c0' title 'FE collisions' noenhanced, \
     '/work/runs/paper/navigate/NODE/trials00-04/plots/trial_02.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#d84315' title 'NODE' noenhanced, \
     '/work/runs/paper/navigate/NODE/trials00-04/plots/trial_02.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#d84315' title 'NODE collisions' noenhanced
set title 'trial 3' noenhanced
plot '/work/runs/paper/navigate/FE/trials00-04/plots/trial_03.dat' index 0 using 1:2:3 with circles fs solid 1.0 lc rgb '#81c784' notitle, \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_03.dat' index 1 using 1:2:3 with circles lw 2 lc rgb '#7b1fa2' title 'waypoints', \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_03.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#1565c0' title 'FE' noenhanced, \
     '/work/runs/paper/navigate/FE/trials00-04/plots/trial_03.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#1565c0' title 'FE collisions' noenhanced, \
     '/work/runs/paper/navigate/NODE/trials00-04/plots/trial_03.dat' index 4 using 1:2 with lines lw 2.5 lc rgb '#d84315' title 'NODE' noenhanced, \
     '/work/runs/paper/navigate/NODE/trials00-04/plots/trial_03.dat' index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#d84315' title 'NODE collisions' noenhanced
unset multiplot
