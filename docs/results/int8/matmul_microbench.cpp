#include <oneapi/dnnl/dnnl.hpp>
#include <chrono>
#include <cstdio>
#include <vector>
#include <cstdint>
#include <cmath>
#include <ctime>
using namespace dnnl; using dt = memory::data_type; using tag = memory::format_tag;
int main(int argc,char**argv){
  engine eng(engine::kind::cpu,0); stream s(eng);
  int M=getenv("M")?atoi(getenv("M")):500,K=128,N=atoi(argv[1]); bool i8 = argv[2][0]=='i'; bool bf=argv[2][0]=='b';
  dt st = i8?dt::u8:(bf?dt::bf16:dt::f32), wt = i8?dt::s8:(bf?dt::bf16:dt::f32);
  dt dst_t = i8 ? (N==6?dt::f32:dt::u8) : (bf&&N!=6?dt::bf16:dt::f32);
  memory::desc src({M,K},st,tag::ab), wei({K,N},wt,tag::any), bia({1,N},dt::f32,tag::ab), dst({M,N},dst_t,tag::ab);
  post_ops po; if(N!=6) po.append_eltwise(1.f,algorithm::eltwise_relu,0,0);
  primitive_attr attr; attr.set_post_ops(po);
  if(i8 && getenv("RT")) attr.set_output_scales(2,{DNNL_RUNTIME_F32_VAL}); else if(i8 && getenv("ST")) attr.set_output_scales(2,std::vector<float>(N,0.5f));
  matmul::primitive_desc pd(matmul::desc(src,wei,bia,dst),attr,eng);
  printf("%s\n",pd.impl_info_str());
  memory ms(src,eng), mw(pd.weights_desc(),eng), mb(bia,eng), md(dst,eng);
  memory::desc scd({N},dt::f32,tag::a); memory msc(scd,eng);
  // bias semantics test: src all 1, wei all 1 (plain), scale 0.5, bias 10
  { memory::desc wp({K,N},wt,tag::ab); memory w0(wp,eng);
    if(i8){ std::fill((int8_t*)w0.get_data_handle(),(int8_t*)w0.get_data_handle()+K*N,1); std::fill((uint8_t*)ms.get_data_handle(),(uint8_t*)ms.get_data_handle()+M*K,1);} 
    else if(!bf){ std::fill((float*)w0.get_data_handle(),(float*)w0.get_data_handle()+K*N,0.01f);} 
    reorder(w0,mw).execute(s,w0,mw); s.wait(); }
  std::fill((float*)mb.get_data_handle(),(float*)mb.get_data_handle()+N,10.f);
  std::fill((float*)msc.get_data_handle(),(float*)msc.get_data_handle()+N,0.5f);
  matmul mm(pd);
  std::unordered_map<int,memory> args={{DNNL_ARG_SRC,ms},{DNNL_ARG_WEIGHTS,mw},{DNNL_ARG_BIAS,mb},{DNNL_ARG_DST,md}};
  if(i8 && getenv("RT")) args[DNNL_ARG_ATTR_OUTPUT_SCALES]=msc;
  mm.execute(s,args); s.wait();
  if(i8){ if(N==6) printf("out=%g (0.5*(128+10)=69 if bias scaled, 0.5*128+10=74 if not)\n",((float*)md.get_data_handle())[0]); else printf("out=%d\n",((uint8_t*)md.get_data_handle())[0]); }
  int R=2000; timespec a,b; clock_gettime(CLOCK_THREAD_CPUTIME_ID,&a);
  for(int r=0;r<R;r++) mm.execute(s,args); s.wait();
  clock_gettime(CLOCK_THREAD_CPUTIME_ID,&b); double us=((b.tv_sec-a.tv_sec)*1e6+(b.tv_nsec-a.tv_nsec)*1e-3)/R;
  printf("%s N=%d: %.2f us, %.1f GOP/s\n",argv[2],N,us,2.0*M*K*N/us/1e3);
}
