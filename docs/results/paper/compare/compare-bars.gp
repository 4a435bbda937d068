# terrafe one-step error per scene: gnuplot compare-bars.gp
set terminal pngcairo size 700,520 font 'DejaVu Sans,11'
set output '/work/runs/paper/compare/compare-bars.png'
set title 'One-step MSE per scene: median over models sharing a label, bars = min-max'
set logscale y
set format y '10^{%T}'
set mytics 10
set grid ytics mytics lw 0.5
set key outside right top
set bmargin 7
set xtics ("scene5\nθ = 0.812\n(stream)" 0, "scene1\nθ = 1\n(stream)" 1, "pavement-ice-crossing\n(stream)" 2) noenhanced
set xrange [-0.6:2.6]
set xlabel 'scene, ordered by iciness θ (pavement → ice)' offset 0,-2.2
set ylabel 'one-step MSE (raw units)'
plot '/work/runs/paper/compare/compare-bars.dat' index 0 using 1:2 with lines lw 1 dt 2 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 0 using 1:2:3:4 with yerrorbars pt 7 ps 1.3 lw 1.5 lc rgb '#1565c0' title 'zero-change (1 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 1 using 1:2 with lines lw 1 dt 2 lc rgb '#c62828' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 1 using 1:2:3:4 with yerrorbars pt 5 ps 1.3 lw 1.5 lc rgb '#c62828' title 'unicycle (1 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 2 using 1:2 with lines lw 1 dt 2 lc rgb '#2e7d32' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 2 using 1:2:3:4 with yerrorbars pt 9 ps 1.3 lw 1.5 lc rgb '#2e7d32' title 'linear-rls (1 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 3 using 1:2 with lines lw 1 dt 2 lc rgb '#6a1b9a' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 3 using 1:2:3:4 with yerrorbars pt 11 ps 1.3 lw 1.5 lc rgb '#6a1b9a' title 'node (3 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 4 using 1:2 with lines lw 1 dt 2 lc rgb '#ef6c00' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 4 using 1:2:3:4 with yerrorbars pt 13 ps 1.3 lw 1.5 lc rgb '#ef6c00' title 'fe-prior (3 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 5 using 1:2 with lines lw 1 dt 2 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 5 using 1:2:3:4 with yerrorbars pt 7 ps 1.3 lw 1.5 lc rgb '#1565c0' title 'fe-offline (3 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 6 using 1:2 with lines lw 1 dt 2 lc rgb '#c62828' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 6 using 1:2:3:4 with yerrorbars pt 5 ps 1.3 lw 1.5 lc rgb '#c62828' title 'fe-window (3 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 7 using 1:2 with lines lw 1 dt 2 lc rgb '#2e7d32' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 7 using 1:2:3:4 with yerrorbars pt 9 ps 1.3 lw 1.5 lc rgb '#2e7d32' title 'fe-rls (3 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 8 using 1:2 with lines lw 1 dt 2 lc rgb '#6a1b9a' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 8 using 1:2:3:4 with yerrorbars pt 11 ps 1.3 lw 1.5 lc rgb '#6a1b9a' title 'fe-rls+cd (3 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 9 using 1:2 with lines lw 1 dt 2 lc rgb '#ef6c00' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 9 using 1:2:3:4 with yerrorbars pt 13 ps 1.3 lw 1.5 lc rgb '#ef6c00' title 'fe-kalman (3 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 10 using 1:2 with lines lw 1 dt 2 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 10 using 1:2:3:4 with yerrorbars pt 7 ps 1.3 lw 1.5 lc rgb '#1565c0' title 'fe-nlms (3 models)' noenhanced, \
     '/work/runs/paper/compare/compare-bars.dat' index 11 using 1:2 with lines lw 1 dt 2 lc rgb '#c62828' notitle, \
     '/work/runs/paper/compare/compare-bars.dat' index 11 using 1:2:3:4 with yerrorbars pt 5 ps 1.3 lw 1.5 lc rgb '#c62828' title 'fe-bayes (3 models)' noenhanced
