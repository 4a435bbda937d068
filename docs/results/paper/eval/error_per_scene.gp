# terrafe one-step error per scene: gnuplot error_per_scene.gp
set terminal pngcairo size 1080,520 font 'DejaVu Sans,11'
set output '/work/runs/paper/eval/error_per_scene.png'
set title 'One-step MSE per scene: median over models sharing a label, bars = min-max'
set logscale y
set format y '10^{%T}'
set mytics 10
set grid ytics mytics lw 0.5
set key outside right top
set bmargin 7
set xtics ("scene0\nθ = 0\n(in-dist.)" 0, "scene6\nθ = 0.25\n(in-dist.)" 1, "scene7\nθ = 0.5\n(in-dist.)" 2, "scene2\nθ = 0.75\n(in-dist.)" 3, "scene5\nθ = 0.812\n(interp.)" 4, "scene3\nθ = 0.875\n(in-dist.)" 5, "scene4\nθ = 0.939\n(in-dist.)" 6, "scene1\nθ = 1\n(extrap.)" 7) noenhanced
set xrange [-0.6:7.6]
set xlabel 'scene, ordered by iciness θ (pavement → ice)' offset 0,-2.2
set ylabel 'one-step MSE (raw units)'
plot '/work/runs/paper/eval/error_per_scene.dat' index 0 using 1:2 with lines lw 1 dt 2 lc rgb '#1565c0' notitle, \
     '/work/runs/paper/eval/error_per_scene.dat' index 0 using 1:2:3:4 with yerrorbars pt 7 ps 1.3 lw 1.5 lc rgb '#1565c0' title 'FE (3 models)' noenhanced, \
     '/work/runs/paper/eval/error_per_scene.dat' index 1 using 1:2 with lines lw 1 dt 2 lc rgb '#c62828' notitle, \
     '/work/runs/paper/eval/error_per_scene.dat' index 1 using 1:2:3:4 with yerrorbars pt 5 ps 1.3 lw 1.5 lc rgb '#c62828' title 'NODE (3 models)' noenhanced
