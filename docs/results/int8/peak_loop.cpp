#include <immintrin.h>
#include <chrono>
#include <cstdio>
#include <ctime>
__attribute__((target("avx512f,avx512vnni,avx512bf16")))
int main(){
  __m512i a[12]; for(int i=0;i<12;i++) a[i]=_mm512_set1_epi32(i);
  __m512i x=_mm512_set1_epi8(1), y=_mm512_set1_epi8(2);
  long N=200000000/12;
  timespec ta,tb; clock_gettime(CLOCK_THREAD_CPUTIME_ID,&ta);
  for(long n=0;n<N;n++){
    #pragma GCC unroll 12
    for(int i=0;i<12;i++) a[i]=_mm512_dpbusd_epi32(a[i],x,y);
    asm volatile(""::"v"(x),"v"(y));
  }
  clock_gettime(CLOCK_THREAD_CPUTIME_ID,&tb); double s=(tb.tv_sec-ta.tv_sec)+(tb.tv_nsec-ta.tv_nsec)*1e-9;
  __m512i t=a[0]; for(int i=1;i<12;i++) t=_mm512_add_epi32(t,a[i]);
  double instr=N*12.0;
  printf("vpdpbusd: %.3g instr/s = %.1f GOP/s (1 core) [%d]\n",instr/s, instr*128/s/1e9, _mm512_reduce_add_epi32(t));
  __m512 f[12]; for(int i=0;i<12;i++) f[i]=_mm512_set1_ps(i);
  __m512bh bx=(__m512bh)_mm512_set1_epi16(0x3f80);
  clock_gettime(CLOCK_THREAD_CPUTIME_ID,&ta);
  for(long n=0;n<N;n++){
    #pragma GCC unroll 12
    for(int i=0;i<12;i++) f[i]=_mm512_dpbf16_ps(f[i],bx,bx);
    asm volatile(""::"v"(bx));
  }
  clock_gettime(CLOCK_THREAD_CPUTIME_ID,&tb); s=(tb.tv_sec-ta.tv_sec)+(tb.tv_nsec-ta.tv_nsec)*1e-9;
  float ft=0; for(int i=0;i<12;i++) ft+=_mm512_reduce_add_ps(f[i]);
  printf("vdpbf16ps: %.3g instr/s = %.1f GFLOP/s (1 core) [%g]\n",instr/s, instr*64/s/1e9, ft);
}
