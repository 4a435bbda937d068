# terrafe training curves: gnuplot training_curves.gp
set terminal pngcairo size 1500,460 font 'DejaVu Sans,11'
set output '/work/runs/paper/eval/training_curves.png'
set multiplot layout 1,3 title 'One-step MSE during training: median over seeds, band = min-max'
set logscale y
set format y '%.0e'
set grid
set key top right
set xlabel 'training step'
set ylabel 'one-step MSE (raw units)'
set title 'in-distribution (test splits)'
plot '/work/runs/paper/eval/training_curves.dat' index 0 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#1565c0' notitle, \
     '/work/runs/paper/eval/training_curves.dat' index 0 using 1:2 with lines lw 2 lc rgb '#1565c0' title 'FE (3)', \
     '/work/runs/paper/eval/training_curves.dat' index 1 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#c62828' notitle, \
     '/work/runs/paper/eval/training_curves.dat' index 1 using 1:2 with lines lw 2 lc rgb '#c62828' title 'NODE (3)'
set title 'interpolation (scene5)'
plot '/work/runs/paper/eval/training_curves.dat' index 2 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#1565c0' notitle, \
     '/work/runs/paper/eval/training_curves.dat' index 2 using 1:2 with lines lw 2 lc rgb '#1565c0' title 'FE (3)', \
     '/work/runs/paper/eval/training_curves.dat' index 3 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#c62828' notitle, \
     '/work/runs/paper/eval/training_curves.dat' index 3 using 1:2 with lines lw 2 lc rgb '#c62828' title 'NODE (3)'
set title 'extrapolation (scene1, ice)'
plot '/work/runs/paper/eval/training_curves.dat' index 4 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#1565c0' notitle, \
     '/work/runs/paper/eval/training_curves.dat' index 4 using 1:2 with lines lw 2 lc rgb '#1565c0' title 'FE (3)', \
     '/work/runs/paper/eval/training_curves.dat' index 5 using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '#c62828' notitle, \
     '/work/runs/paper/eval/training_curves.dat' index 5 using 1:2 with lines lw 2 lc rgb '#c62828' title 'NODE (3)'
unset multiplot
